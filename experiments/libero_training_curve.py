"""The LIBERO policy's training curve: its loss, and the raw policy's nominal screening
success at the end of training.

    python experiments/libero_training_curve.py \
        --screening=outputs/libero_screening/results.json \
        --output_dir=experiments/results/libero_curve

``--checkpoint`` is the policy (default: the shipped one, whose ``training_log.json`` holds
the loss every ``log_every`` steps); ``--screening`` a ``libero_eval.py`` results file with
the raw policy's nominal cell (``--methods=vla --split=screening``). Writes curve.json and
curve.png.
"""

from __future__ import annotations

import json
import pathlib

from absl import app, flags

from byovla_jax.libero.policy import SHIPPED_CHECKPOINT
from byovla_jax.runs import cli
from byovla_jax.viz import training_curve

_CHECKPOINT = flags.DEFINE_string("checkpoint", str(SHIPPED_CHECKPOINT), "the policy")
_SCREENING = flags.DEFINE_string("screening", None, "results.json of the raw screening run")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/libero_curve", "curve.json, curve.png")


def _screening_point(path, step: int) -> list[dict]:
    """The raw policy's nominal screening cell of a results file, at ``step``."""
    if not path:
        return []
    cells = json.loads(pathlib.Path(path).read_text())["results"]
    cell = next((c for c in cells if (c["method"], c["condition"]) == ("vla", "nominal")), None)
    if cell is None:
        raise app.UsageError(f"{path} has no vla/nominal cell")
    keys = ("successes", "trials", "rate", "ci_low", "ci_high")
    return [{"step": step, **{k: cell[k] for k in keys}}]


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    log = json.loads((pathlib.Path(_CHECKPOINT.value) / "training_log.json").read_text())
    steps = log["config"]["num_steps"]
    curve = {
        "loss": log["log"],
        "screening": _screening_point(_SCREENING.value, steps),
        "train_seconds": log["train_seconds"],
        "config": log["config"],
    }
    out = pathlib.Path(_OUTPUT_DIR.value)
    out.mkdir(parents=True, exist_ok=True)
    (out / "curve.json").write_text(json.dumps(curve, indent=1))
    title = "LIBERO Octo (libero_object): training curve (95% Wilson interval)"
    training_curve.plot(curve, out / "curve.png", title)
    print(f"curve.json and curve.png in {out}")


if __name__ == "__main__":
    cli.run(main)
