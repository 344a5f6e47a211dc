r"""The batched BYOVLA step against one episode at a time (``byovla_jax/bench/batched_step.py``).

    python experiments/bench_batched_step.py --sizes=1,4,16 --output_dir=outputs/bench_step
    python experiments/bench_batched_step.py --platform=cpu --sizes=1,2 --repeats=1   # a check

Writes ``results.json`` (reloadable), ``batched_step.png`` and prints the table. On a GPU
machine ``bash experiments/gpu_table.sh`` runs it beside the probe benchmark.
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.bench.batched_step import StepBenchConfig, run
from byovla_jax.runs import cli

_SIZES = flags.DEFINE_list("sizes", ["1", "4", "16", "64"], "episodes stepped together (B)")
_CONDITION = flags.DEFINE_string("condition", "objects", "the kitchenette condition's scenes")
_SAMPLES = flags.DEFINE_integer("samples", 5, "K, action chunks per probe row")
_REPEATS = flags.DEFINE_integer("repeats", 3, "timed runs per size (median)")
_SEED = flags.DEFINE_integer("seed", 0, "the scenes' and the keys' seed")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/bench_batched_step", "results folder")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    cfg = StepBenchConfig(
        sizes=tuple(int(x) for x in _SIZES.value),
        condition=_CONDITION.value,
        num_samples=_SAMPLES.value,
        repeats=_REPEATS.value,
        seed=_SEED.value,
    )
    run(cfg, pathlib.Path(_OUTPUT_DIR.value))


if __name__ == "__main__":
    cli.run(main)
