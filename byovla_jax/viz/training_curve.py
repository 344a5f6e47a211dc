"""A policy's training curve as a figure: the loss and the raw policy's screening success.

    plot({"loss": [{step, loss}], "screening": [{step, rate, ci_low, ci_high}]}, path, title)

The kitchenette's curve (``kitchenette.curve``) has a screening point per milestone; the
LIBERO policy's (``experiments/libero_training_curve.py``) one, its final screening.
"""

from __future__ import annotations


def plot(curve: dict, path, title: str) -> None:
    """Writes a training curve to ``path`` (PNG): ``curve["loss"]`` ({step, loss} rows; log
    scale, left axis) and ``curve["screening"]`` ({step, rate, ci_low, ci_high} points: the
    raw policy's nominal screening success in % with its Wilson 95% interval, right axis)
    against the training step."""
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
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
