"""Trains the kitchenette's small Octo by behaviour cloning on scripted expert demos.

    python experiments/train_kitchenette_policy.py \
        --output_dir=byovla_jax/kitchenette/assets/kitchenette_octo --overwrite \
        --workdir=~/byovla_runs/kitchenette

reproduces the shipped checkpoint (about 65 minutes on 2 CPU cores: 1000 demonstrations
~10 min, 12000 steps ~55 min). With ``--workdir`` (a folder outside the repository) the
training state is saved there every few minutes with orbax and the demonstrations are
cached; after an interruption the same command with ``--resume`` continues where it
stopped and sees the same data and batches. Settings:
``experiments/configs/train_kitchenette.py``, overridden with e.g.
``--config.num_steps=500``. The checkpoint directory is a regular Octo checkpoint (plus
``tokenizer/`` and ``training_log.json``) that ``load_octo`` reads. ``--platform=cpu``
forces the CPU (default: JAX picks the device).
"""

from __future__ import annotations

import pathlib
import shutil

import jax
from absl import app, flags
from ml_collections import config_flags

from byovla_jax.kitchenette import training as kitchenette
from byovla_jax.rng import named_keys
from byovla_jax.runs import cli
from experiments.train_paths import check_paths, write_training_log  # noqa: F401 - re-exported (tests)

_CONFIG = config_flags.DEFINE_config_file(
    "config", str(pathlib.Path(__file__).parent / "configs" / "train_kitchenette.py")
)
_OUTPUT_DIR = flags.DEFINE_string(
    "output_dir", str(kitchenette.SHIPPED_CHECKPOINT), "checkpoint directory"
)
_OVERWRITE = flags.DEFINE_bool("overwrite", False, "replace an existing checkpoint directory")
_WORKDIR = flags.DEFINE_string(
    "workdir",
    None,
    "folder outside the repository for the resumable training state (orbax, every few "
    "minutes), the demonstration cache and the loss log; default: no intermediate state",
)
_RESUME = flags.DEFINE_bool("resume", False, "continue the run saved in --workdir")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    if _PLATFORM.value:
        jax.config.update("jax_platforms", _PLATFORM.value)
    config = _CONFIG.value
    out, workdir = check_paths(_OUTPUT_DIR.value, _WORKDIR.value, _OVERWRITE.value, _RESUME.value)
    k_init, k_train = named_keys(jax.random.key(config.seed), "init", "train")
    tokenizer = kitchenette.build_tokenizer()
    data = kitchenette.cached_demos(config, workdir)
    print(
        f"{len(data['images'])} frames from {len(data['episode_success'])} episodes "
        f"(expert success {data['episode_success'].mean():.0%})"
    )
    stats = kitchenette.action_stats(data["actions"], data["action_mask"])
    model = kitchenette.build_model(k_init, config, tokenizer, stats)
    result = kitchenette.train(k_train, model, data, config, workdir=workdir, resume=_RESUME.value)
    if out.exists():
        shutil.rmtree(out)
    kitchenette.save(result.model, out, tokenizer)
    write_training_log(out, config, result, data)


if __name__ == "__main__":
    cli.run(main)
