r"""Expert demonstrations on LIBERO as an RLDS dataset, in resumable shards.

    python experiments/libero_demos.py --suite=libero_object --episodes_per_task=50 \
        --output_dir=/work/libero_demos                     # the full set (see the timing)
    python experiments/libero_demos.py --episodes_per_task=2 --tasks=0 --output_dir=/tmp/d

Needs the ``libero`` extra. Scenes come from LIBERO's placement sampler, seeded from
``--seed``; finished shards are skipped on a rerun, so an interrupted run resumes. Read it
back with ``byovla_jax.data.RLDSDataset(output_dir + "/libero_object_expert")``.
"""

from __future__ import annotations

import json

from absl import app, flags

from byovla_jax.libero.collect import CollectConfig, collect
from byovla_jax.runs import cli

_SUITE = flags.DEFINE_string("suite", "libero_object", "the LIBERO suite")
_EPISODES = flags.DEFINE_integer("episodes_per_task", 50, "successful episodes per task")
_PER_SHARD = flags.DEFINE_integer("episodes_per_shard", 5, "episodes per shard")
_TASKS = flags.DEFINE_list("tasks", None, "task ids (default: all)")
_IMAGE_SIZE = flags.DEFINE_integer("image_size", 128, "frame side in pixels")
_SEED = flags.DEFINE_integer("seed", 0, "the collection's seed")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/libero_demos", "output folder")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    config = CollectConfig(
        suite=_SUITE.value,
        episodes_per_task=_EPISODES.value,
        episodes_per_shard=_PER_SHARD.value,
        tasks=None if _TASKS.value is None else tuple(int(t) for t in _TASKS.value),
        image_size=_IMAGE_SIZE.value,
        seed=_SEED.value,
    )
    summary = collect(config, _OUTPUT_DIR.value)
    print(json.dumps({k: v for k, v in summary.items() if k != "info"}))


if __name__ == "__main__":
    cli.run(main)
