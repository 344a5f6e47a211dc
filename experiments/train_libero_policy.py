"""Trains a small language-conditioned Octo on LIBERO demonstrations (RLDS) with the trainer.

    python experiments/train_libero_policy.py \
        --data_dir=/work/libero_demos/libero_object_expert/1.0.0 \
        --workdir=~/byovla_runs/libero --output_dir=~/byovla_runs/libero_octo

reads the demonstrations with ``byovla_jax.data.rlds`` (no LIBERO install needed), trains
the kitchenette's small Octo on them (``experiments/configs/train_libero.py``; override
with e.g. ``--steps=500`` or ``--config.batch_size=32``) and writes an Octo checkpoint plus
``tokenizer/``, ``instructions.json`` and ``training_log.json`` (the training curve) that
``byovla_jax.create_policy("libero", output_dir)`` loads. With ``--workdir`` the training
state is saved there (orbax, every few minutes and every milestone) with the frames cached;
after an interruption the same command with ``--resume`` continues where it stopped, with
the same batches. ``--seed`` sets the init, batch and noise streams.
"""

from __future__ import annotations

import pathlib
import shutil

import jax
from absl import app, flags
from ml_collections import config_flags

from byovla_jax.libero import training as libero
from byovla_jax.rng import named_keys
from byovla_jax.runs import cli
from byovla_jax.training import loop
from byovla_jax.training import model as trainer
from experiments.train_paths import check_paths, write_training_log

_CONFIG = config_flags.DEFINE_config_file(
    "config", str(pathlib.Path(__file__).parent / "configs" / "train_libero.py")
)
_DATA_DIR = flags.DEFINE_string("data_dir", None, "RLDS version folder of the demonstrations")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", None, "checkpoint directory")
_OVERWRITE = flags.DEFINE_bool("overwrite", False, "replace an existing checkpoint directory")
_WORKDIR = flags.DEFINE_string(
    "workdir", None, "folder for the resumable training state, the frame cache and the log"
)
_RESUME = flags.DEFINE_bool("resume", False, "continue the run saved in --workdir")
_STEPS = flags.DEFINE_integer("steps", None, "training steps (default: the config's)")
_SEED = flags.DEFINE_integer("seed", None, "seed (default: the config's)")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
flags.mark_flags_as_required(["data_dir", "output_dir"])


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    if _PLATFORM.value:
        jax.config.update("jax_platforms", _PLATFORM.value)
    config = _CONFIG.value
    if _STEPS.value is not None:
        config.num_steps = _STEPS.value
    if _SEED.value is not None:
        config.seed = _SEED.value
    out, workdir = check_paths(_OUTPUT_DIR.value, _WORKDIR.value, _OVERWRITE.value, _RESUME.value)
    k_init, k_train = named_keys(jax.random.key(config.seed), "init", "train")
    data, instructions = libero.cached_demos(config, _DATA_DIR.value, workdir)
    print(
        f"{len(data['images'])} frames from {len(data['episode_success'])} episodes, "
        f"{len(instructions)} tasks (expert success {data['episode_success'].mean():.0%})"
    )
    tokenizer = libero.build_tokenizer(instructions)
    stats = trainer.action_stats(data["actions"], data["action_mask"])
    model = libero.build_model(k_init, config, tokenizer, stats)
    result = loop.train(
        k_train,
        model,
        data,
        config,
        instructions=instructions,
        dataset_name=libero.DATASET_NAME,
        workdir=workdir,
        resume=_RESUME.value,
    )
    if out.exists():
        shutil.rmtree(out)
    loop.save(result.model, out, tokenizer)
    libero.write_instructions(out, instructions)
    write_training_log(out, config, result, data, episodes=int(len(data["episode_success"])))


if __name__ == "__main__":
    cli.run(main)
