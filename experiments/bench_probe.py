r"""Probe performance: the project's batched probe against the release's schedule and the limit.

Measured in one run, on one machine, per model (Octo-Small / Octo-Base sized with random
weights, window 1, primary camera only; or the analytic policy for a quick check):

  limit      R + 1 plain forward passes of the model, one batch (Octo: the transformer on
             the instruction's precomputed T5 output, as the probe feeds it: the encoder
             depends only on the instruction and runs once per instruction, outside every
             probe; analytic: its sampler with one sample)
  limit_t5   Octo only: the same R + 1 passes with the T5 encoder run inside on every row
             (the released model's plain forward pass on token ids)
  probe      ``probe.run_probe``: perturbation + R + 1 rows x K samples + Eq. 1, one jit
  release    the authors' schedule with the same model code: the original and then every
             region as a separate call on a batch of K identical images (one sample per
             row, each row its own noise), Delta on the host; token ids in, so T5 runs
             inside every call on all K rows, as in the release
  colours    background colour search: M candidates in one call of 2M rows (ours) against
             the release's 2K batch-1 calls per colour; time per colour tried
  step       a full BYOVLA step (probe + OpenCV inpainting + one colour-search round),
             every region edited (thresholds 0: the worst case)

Every figure is the median of ``--repeats`` runs after ``--warmup`` runs; the first call of
each measurement is reported separately as ``first_s`` (compilation + one run). The probe
also records how many new traces each measurement caused, to show that changing R within
a padding bucket does not recompile. Results: ``results.json`` (reloadable), a printed ratio
table, ``probe_times.png``.

    python experiments/bench_probe.py --models octo-small --grid full \
        --output_dir outputs/bench_small
    python experiments/bench_probe.py --models octo-base --grid cross \
        --output_dir outputs/bench_base
    python experiments/bench_probe.py --models analytic --regions 1,3,5,8 --samples 1,5,10
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.runs import cli
from byovla_jax.runs.bench_probe import BenchConfig, run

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
    )
    run(cfg, pathlib.Path(_OUTPUT_DIR.value))


if __name__ == "__main__":
    app.run(main)
