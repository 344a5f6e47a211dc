"""Training curve of a kitchenette policy run: loss and raw nominal screening success at the
run's saved milestone steps.

    python experiments/kitchenette_training_curve.py --workdir=~/byovla_runs/kitchenette \
        --steps=2000,4000,6000,8000,10000,12000 --output_dir=outputs/kitchenette_curve

``--workdir`` is the training run's ``--workdir``; ``--checkpoint`` its final checkpoint
(default: the shipped one). Writes curve.json and curve.png.
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.kitchenette import curve as kitchenette_curve
from byovla_jax.kitchenette import training as kitchenette
from byovla_jax.runs import cli

_WORKDIR = flags.DEFINE_string("workdir", None, "the training run's --workdir", required=True)
_CHECKPOINT = flags.DEFINE_string(
    "checkpoint", str(kitchenette.SHIPPED_CHECKPOINT), "the run's final checkpoint"
)
_STEPS = flags.DEFINE_list("steps", ["2000", "4000", "6000", "8000", "10000", "12000"], "steps")
_TRIALS = flags.DEFINE_integer("trials", 100, "screening episodes per milestone")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/kitchenette_curve", "outputs")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    steps = [int(s) for s in _STEPS.value]
    workdir = pathlib.Path(_WORKDIR.value).expanduser().absolute()
    curve = kitchenette_curve.run(
        workdir, _CHECKPOINT.value, steps, _TRIALS.value, _OUTPUT_DIR.value
    )
    for p in curve["screening"]:
        print(f"step {p['step']:>6}: nominal {p['rate']:.0%} ({p['successes']}/{p['trials']})")
    print(f"curve.json and curve.png in {_OUTPUT_DIR.value}")


if __name__ == "__main__":
    cli.run(main)
