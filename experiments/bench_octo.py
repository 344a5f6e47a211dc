"""Latency of Octo's transformer forward pass and of the policy's sample_actions.

Random weights, float32, on whatever backend JAX picks (``--platform=cpu`` forces the CPU);
what is timed is described in ``byovla_jax/bench/octo.py``.

    python experiments/bench_octo.py --output_dir=outputs/bench_octo
    python experiments/bench_octo.py --sizes=octo-small-1.5 --repeats=3 --wrist
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.bench.octo import OctoBenchConfig, run
from byovla_jax.runs import cli

_SIZES = flags.DEFINE_list("sizes", ["octo-small-1.5", "octo-base-1.5"], "Named Octo configs.")
_BATCHES = flags.DEFINE_list("batches", ["1", "6"], "Batch sizes (R + 1 for R regions).")
_WINDOWS = flags.DEFINE_list("windows", ["1", "2"], "Observation windows.")
_NUM_SAMPLES = flags.DEFINE_integer("num_samples", 5, "K action samples per image.")
_REPEATS = flags.DEFINE_integer("repeats", 5, "Timed calls per setting (median reported).")
_WRIST = flags.DEFINE_bool("wrist", False, "Also feed a (blank, padded) wrist camera.")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/bench_octo", "Folder of bench_octo.json.")
_SEED = flags.DEFINE_integer("seed", 0, "Seed for weights and inputs.")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    cfg = OctoBenchConfig(
        sizes=tuple(_SIZES.value),
        batches=tuple(int(x) for x in _BATCHES.value),
        windows=tuple(int(x) for x in _WINDOWS.value),
        num_samples=_NUM_SAMPLES.value,
        repeats=_REPEATS.value,
        wrist=_WRIST.value,
        seed=_SEED.value,
    )
    run(cfg, pathlib.Path(_OUTPUT_DIR.value))


if __name__ == "__main__":
    cli.run(main)
