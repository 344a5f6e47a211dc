"""The training curve of the kitchenette policy: loss, and raw screening success at milestones.

    run(workdir, checkpoint, steps, trials, output_dir, eval_config) -> {"loss", "screening"}

For each saved milestone step of a training run (``workdir/state``, kept every
``milestone_every`` steps) the milestone's params replace the final checkpoint's and the raw
policy runs ``trials`` nominal episodes on the protocol's screening seeds. Writes
``curve.json`` and ``curve.png`` (loss and screening success against the step).
"""

from __future__ import annotations

import json
import pathlib
import tempfile

from byovla_jax.kitchenette import evaluation as kitchenette_eval
from byovla_jax.kitchenette import training as kitchenette
from byovla_jax.viz import training_curve


def run(workdir, checkpoint, steps, trials: int, output_dir, config) -> dict:
    """``config``: the evaluation settings (``experiments/configs/kitchenette_eval.py``)."""
    out = pathlib.Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = json.loads((pathlib.Path(checkpoint) / "training_log.json").read_text())
    model = kitchenette.load_model(checkpoint)
    tokenizer = kitchenette.build_tokenizer()
    points = []
    for step in steps:
        model.params = kitchenette.milestone_params(workdir, model, step)
        with tempfile.TemporaryDirectory() as tmp:
            kitchenette.save(model, pathlib.Path(tmp) / "octo", tokenizer)
            c = config.copy_and_resolve_references()
            c.methods, c.conditions, c.split, c.trials = "vla", "nominal", "screening", trials
            c.checkpoint = str(pathlib.Path(tmp) / "octo")
            cell = kitchenette_eval.run(c, out / f"step_{step}")[0]
        points.append(
            {
                "step": step,
                "successes": cell["successes"],
                "trials": cell["trials"],
                "rate": cell["rate"],
                "ci_low": cell["ci_low"],
                "ci_high": cell["ci_high"],
            }
        )
    curve = {"loss": log["log"], "screening": points, "train_seconds": log["train_seconds"]}
    (out / "curve.json").write_text(json.dumps(curve, indent=1))
    plot(curve, out / "curve.png")
    return curve


def plot(curve: dict, path) -> None:
    """Writes ``curve.png`` (at ``path``) of a :func:`run` result (``viz.training_curve``)."""
    training_curve.plot(curve, path, "Kitchenette Octo: training curve (95% Wilson intervals)")
