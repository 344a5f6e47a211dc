"""Trains the kitchenette's small Octo by behaviour cloning on scripted expert demos.

    python experiments/train_kitchenette_policy.py \
        --output_dir byovla_jax/sim/assets/kitchenette_octo

reproduces the shipped checkpoint (about 15 minutes on 2 shared CPU cores: demos ~3 min,
2400 steps ~12 min). Settings live in
``byovla_jax.sim.policy.policy_config`` and can be overridden, e.g.
``--config.num_steps=500``. The checkpoint directory is a regular Octo checkpoint (plus
``tokenizer/`` and ``training_log.json``) that ``load_octo`` reads.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402
from absl import app, flags  # noqa: E402
from ml_collections import config_flags  # noqa: E402

from byovla_jax.rng import named_keys  # noqa: E402
from byovla_jax.sim import policy  # noqa: E402

_OUT = flags.DEFINE_string("output_dir", str(policy.SHIPPED_CHECKPOINT), "checkpoint directory")
_OVERWRITE = flags.DEFINE_bool("overwrite", False, "replace an existing checkpoint directory")
_WORKDIR = flags.DEFINE_string(
    "workdir",
    None,
    "folder outside the repository for the resumable training state (orbax, every few "
    "minutes), the demonstration cache and the loss log; default: no intermediate state",
)
_RESUME = flags.DEFINE_bool("resume", False, "continue the run saved in --workdir")
_CONFIG = config_flags.DEFINE_config_dict("config", policy.policy_config())


def _demos(config, workdir):
    """The demonstrations, cached in ``workdir`` (they depend on the config only)."""
    keys = ("images", "actions", "action_mask", "task", "episode_success")
    cache = workdir / "demos.npz" if workdir is not None else None
    meta = json.dumps(
        {
            k: config[k]
            for k in (
                "seed",
                "num_episodes",
                "episode_steps",
                "expert_noise",
                "image_size",
                "action_horizon",
            )
        }
    )
    if cache is not None and cache.exists():
        with np.load(cache) as z:
            if str(z["meta"]) == meta:
                print(f"demonstrations from {cache}")
                return {k: z[k] for k in keys}
    data = policy.collect_demos(config)
    if cache is not None:
        workdir.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp.npz")
        np.savez(tmp, meta=meta, **data)
        tmp.replace(cache)
    return data


def main(argv):
    del argv
    config = _CONFIG.value
    out = pathlib.Path(_OUT.value).expanduser().absolute()
    if out.exists() and not _OVERWRITE.value:
        raise app.UsageError(f"{out} exists; pass --overwrite to replace it")
    workdir = pathlib.Path(_WORKDIR.value).expanduser().absolute() if _WORKDIR.value else None
    if _RESUME.value and workdir is None:
        raise app.UsageError("--resume needs --workdir (the folder of the run to continue)")
    key = jax.random.key(config.seed)
    k_init, k_train = named_keys(key, "init", "train")
    tokenizer = policy.build_tokenizer()
    data = _demos(config, workdir)
    print(
        f"{len(data['images'])} frames from {len(data['episode_success'])} episodes "
        f"(expert success {data['episode_success'].mean():.0%})"
    )
    stats = policy.action_stats(data["actions"], data["action_mask"])
    model = policy.build_model(k_init, config, tokenizer, stats)
    result = policy.train(k_train, model, data, config, workdir=workdir, resume=_RESUME.value)
    if out.exists():
        shutil.rmtree(out)
    policy.save(result.model, out, tokenizer)
    log = {
        "config": config.to_dict(),
        "losses": result.losses,
        "log": result.log,
        "train_seconds": result.log[-1]["elapsed_s"] if result.log else result.seconds,
        "frames": int(len(data["images"])),
        "expert_success": float(data["episode_success"].mean()),
    }
    (out / "training_log.json").write_text(json.dumps(log, indent=1, default=list))
    print(f"saved {out} (training {result.seconds:.0f} s, final loss {result.losses[-1]:.4f})")


if __name__ == "__main__":
    app.run(main)
