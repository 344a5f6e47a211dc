r"""Smallest end-to-end BYOVLA run: analytic policy + fixed localizer on a synthetic frame.

The policy's x action follows the mean colour of the frame's top-left quadrant, so the
distractors touching that quadrant are the ones it is sensitive to; BYOVLA should remove
those and leave the rest. Writes original.png, edited_<step>.png, report.json (per-frame
probe reports and actions) into --output_dir.

    python experiments/demo_byovla.py --output_dir outputs/demo          # byovla_jax/runs/demo.py
    python experiments/demo_byovla.py --output_dir outputs/demo_all --selector all
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.runs import cli
from byovla_jax.runs.demo import run

_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/demo_byovla", "where results are written")
_SEED = flags.DEFINE_integer("seed", 0, "PRNG seed (frame texture and BYOVLA's keys)")
_SELECTOR = flags.DEFINE_string("selector", "probe", "'probe' (BYOVLA) or 'all' (BYOVLA\\Sens)")
_STEPS = flags.DEFINE_integer("steps", 3, "frames to run (the probe runs on the first)")
_NUM_SAMPLES = flags.DEFINE_integer("num_samples", 5, "K, action samples per image")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    run(pathlib.Path(_OUTPUT_DIR.value), _SEED.value, _SELECTOR.value, _STEPS.value,
        _NUM_SAMPLES.value)


if __name__ == "__main__":
    cli.run(main)
