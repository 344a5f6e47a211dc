r"""Latency of GradCAM (one forward + one backward pass) against BYOVLA's probe and plain acting.

What is timed is described in ``byovla_jax/bench/gradcam.py``; writes timing.json and
timing.png to ``--output_dir``. ``--platform=cpu`` forces the CPU.

    python experiments/gradcam_timing.py --size=small --output_dir=outputs/gradcam_timing
    python experiments/gradcam_timing.py --size=base --regions=5 --num_samples=5
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.bench.gradcam import run
from byovla_jax.runs import cli

_SIZE = flags.DEFINE_enum("size", "small", ["tiny", "small", "base"], "transformer size")
_IMAGE_SIZE = flags.DEFINE_integer("image_size", 256, "model input size (square)")
_REGIONS = flags.DEFINE_integer("regions", 5, "R, task-irrelevant regions for the probe")
_NUM_SAMPLES = flags.DEFINE_integer("num_samples", 5, "K, action samples per image")
_REPEATS = flags.DEFINE_integer("repeats", 5, "timed calls per method (after a warm-up)")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/gradcam_timing", "results folder")
_SEED = flags.DEFINE_integer("seed", 0, "PRNG seed")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    result = run(pathlib.Path(_OUTPUT_DIR.value), _SIZE.value, _IMAGE_SIZE.value, _REGIONS.value,
                 _NUM_SAMPLES.value, _REPEATS.value, _SEED.value)
    for name, t in result["timings"].items():
        print(f"{name:8s} median {1e3 * t['median_s']:8.1f} ms   first call {t['first_s']:6.1f} s")


if __name__ == "__main__":
    cli.run(main)
