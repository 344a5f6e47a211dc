r"""Probe performance: the batched probe against the release's schedule and the limit.

What is measured (limit, limit_t5, probe, release, colours, step) and how is described in
``byovla_jax/bench/probe.py``. Results: ``results.json`` (reloadable), a printed ratio
table, ``probe_times.png`` in ``--output_dir``.

    python experiments/bench_probe.py --models=octo-small --grid=full \
        --output_dir=outputs/bench_small
    python experiments/bench_probe.py --models=octo-base --grid=cross \
        --output_dir=outputs/bench_base
    python experiments/bench_probe.py --models=analytic --regions=1,3,5,8 --samples=1,5,10
    python experiments/bench_probe.py --models=octo-small --regions=5 --samples=5 \
        --grid=cross --release=target --window=2 --output_dir=outputs/bench_small_w2
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.bench.probe import BenchConfig, run
from byovla_jax.runs import cli

__all__ = ["BenchConfig", "run"]

_MODELS = flags.DEFINE_list("models", ["octo-small"], "octo-small, octo-base, octo-tiny, analytic")
_REGIONS = flags.DEFINE_list("regions", ["1", "3", "5", "8"], "R values")
_SAMPLES = flags.DEFINE_list("samples", ["1", "5", "10"], "K values")
_GRID = flags.DEFINE_enum("grid", "full", ["full", "cross"], "all (R, K) or R at K=5 plus K at R=5")
_RELEASE = flags.DEFINE_enum(
    "release", "cross", ["full", "cross", "target"], "release schedule grid"
)
_CANDIDATES = flags.DEFINE_integer("candidates", 8, "M, colours per search round")
_REPEATS = flags.DEFINE_integer("repeats", 3, "timed runs per measurement (median)")
_WARMUP = flags.DEFINE_integer("warmup", 1, "untimed runs after the first call")
_IMAGE_SIZE = flags.DEFINE_integer("image_size", 256, "frame size (Octo's primary camera: 256)")
_SEED = flags.DEFINE_integer("seed", 0, "PRNG seed")
_WINDOW = flags.DEFINE_integer(
    "window", 1, "Octo's observation window (> 1: a full history of past frames)"
)
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/bench_probe", "where results are written")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    cfg = BenchConfig(
        models=tuple(_MODELS.value),
        regions=tuple(int(x) for x in _REGIONS.value),
        samples=tuple(int(x) for x in _SAMPLES.value),
        grid=_GRID.value,
        release=_RELEASE.value,
        candidates=_CANDIDATES.value,
        repeats=_REPEATS.value,
        warmup=_WARMUP.value,
        image_size=_IMAGE_SIZE.value,
        seed=_SEED.value,
        window=_WINDOW.value,
    )
    run(cfg, pathlib.Path(_OUTPUT_DIR.value))


if __name__ == "__main__":
    cli.run(main)
