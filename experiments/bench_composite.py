r"""The composite mode's cost per frame against editing every frame (``bench/composite.py``).

    python experiments/bench_composite.py --frames=12 --output_dir=outputs/bench_composite

Prints the table and writes ``results.json`` (and the reference it used) to --output_dir.
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.bench.composite import CompositeBenchConfig, run, table
from byovla_jax.runs import cli

_FRAMES = flags.DEFINE_integer("frames", 12, "frames per episode (the first is the probe)")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/bench_composite", "results folder")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    rows = run(CompositeBenchConfig(frames=_FRAMES.value), pathlib.Path(_OUTPUT_DIR.value))
    print(table(rows))


if __name__ == "__main__":
    app.run(main)
