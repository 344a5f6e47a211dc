r"""The reference editor on screening trials: a reference under another light and a camera
moved by a few pixels (``byovla_jax/kitchenette/reference_check.py``).

    python experiments/kitchenette_reference_check.py --trials=10 \
        --output_dir=outputs/kitchenette_reference_check

Screening trials only (the evaluation split is never touched). Prints the summary table and
writes ``results.json`` (every region's row and the summary; ``reference_check.load``
reads it back) and ``results.md`` to --output_dir.
"""

from __future__ import annotations

from absl import app, flags

from byovla_jax.factory import create_policy
from byovla_jax.kitchenette import reference_check
from byovla_jax.kitchenette.policy import SHIPPED_CHECKPOINT
from byovla_jax.runs import cli

_TRIALS = flags.DEFINE_integer("trials", 10, "screening trials 0 .. trials - 1")
_CONDITIONS = flags.DEFINE_list("conditions", list(reference_check.CONDITIONS), "conditions")
_SHIFT = flags.DEFINE_list("shift_px", ["3", "-2"], "the moved camera's dx,dy (pixels)")
_CHECKPOINT = flags.DEFINE_string("checkpoint", None, "policy (default: the shipped one)")
_OUTPUT_DIR = flags.DEFINE_string(
    "output_dir", "outputs/kitchenette_reference_check", "results folder"
)
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    if _TRIALS.value < 1 or len(_SHIFT.value) != 2:
        raise app.UsageError("--trials must be >= 1 and --shift_px two numbers dx,dy")
    cli.force_platform(_PLATFORM.value)
    dx, dy = (float(v) for v in _SHIFT.value)
    policy = create_policy("kitchenette", _CHECKPOINT.value or str(SHIPPED_CHECKPOINT)).policy
    try:
        results = reference_check.run(
            policy,
            range(_TRIALS.value),
            _OUTPUT_DIR.value,
            conditions=_CONDITIONS.value,
            shift_px=(dx, dy),
        )
    except ValueError as e:
        raise app.UsageError(str(e)) from None
    print(reference_check.format_summary(results["summary"]))
    print(f"rows and summary in {_OUTPUT_DIR.value}/results.json")


if __name__ == "__main__":
    app.run(main)
