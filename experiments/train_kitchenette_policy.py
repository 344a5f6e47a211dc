"""Trains the kitchenette's small Octo by behaviour cloning on scripted expert demos.

    python experiments/train_kitchenette_policy.py \
        --output_dir byovla_jax/training/assets/kitchenette_octo

reproduces the shipped checkpoint (about 15 minutes on 2 shared CPU cores: demos ~3 min,
2400 steps ~12 min). Settings live in
``byovla_jax.training.kitchenette.policy_config`` and can be overridden, e.g.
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
from absl import app, flags  # noqa: E402
from ml_collections import config_flags  # noqa: E402

from byovla_jax.training import kitchenette as policy  # noqa: E402

_OUT = flags.DEFINE_string("output_dir", str(policy.SHIPPED_CHECKPOINT), "checkpoint directory")
_OVERWRITE = flags.DEFINE_bool("overwrite", False, "replace an existing checkpoint directory")
_CONFIG = config_flags.DEFINE_config_dict("config", policy.policy_config())


def main(argv):
    del argv
    config = _CONFIG.value
    out = pathlib.Path(_OUT.value)
    if out.exists():
        if not _OVERWRITE.value:
            raise app.UsageError(f"{out} exists; pass --overwrite to replace it")
        shutil.rmtree(out)
    key = jax.random.key(config.seed)
    k_data, k_init, k_train = jax.random.split(key, 3)
    tokenizer = policy.build_tokenizer()
    data = policy.collect_demos(k_data, config)
    print(
        f"{len(data['images'])} frames from {len(data['episode_success'])} episodes "
        f"(expert success {data['episode_success'].mean():.0%})"
    )
    stats = policy.action_stats(data["actions"], data["action_mask"])
    model = policy.build_model(k_init, config, tokenizer, stats)
    result = policy.train(k_train, model, data, config)
    policy.save(result.model, out, tokenizer)
    log = {
        "config": config.to_dict(),
        "losses": result.losses,
        "train_seconds": result.seconds,
        "frames": int(len(data["images"])),
        "expert_success": float(data["episode_success"].mean()),
    }
    (out / "training_log.json").write_text(json.dumps(log, indent=1, default=list))
    print(f"saved {out} (training {result.seconds:.0f} s, final loss {result.losses[-1]:.4f})")


if __name__ == "__main__":
    app.run(main)
