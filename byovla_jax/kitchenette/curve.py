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
    """Writes ``curve.png`` (at ``path``) of a :func:`run` result: the diffusion loss (log
    scale, left axis) and the screening success rate in % with its Wilson 95% interval
    (right axis) against the training step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot([r["step"] for r in curve["loss"]], [r["loss"] for r in curve["loss"]], color="0.4")
    ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("diffusion loss", color="0.4")
    ax2 = ax.twinx()
    s = curve["screening"]
    x = [p["step"] for p in s]
    y = [100 * p["rate"] for p in s]
    err = [
        [100 * (p["rate"] - p["ci_low"]) for p in s],
        [100 * (p["ci_high"] - p["rate"]) for p in s],
    ]
    ax2.errorbar(x, y, yerr=err, fmt="o-", color="tab:blue", capsize=3)
    for xi, yi in zip(x, y, strict=True):
        ax2.annotate(
            f"{yi:.0f}%",
            (xi, yi),
            textcoords="offset points",
            xytext=(0, 6),
            ha="center",
            fontsize=8,
            color="tab:blue",
        )
    ax2.set_ylim(0, 105)
    ax2.set_ylabel("nominal screening success (%)", color="tab:blue")
    ax.set_title("Kitchenette Octo: training curve (95% Wilson intervals)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
