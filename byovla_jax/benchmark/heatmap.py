"""The success figure for many rows: a methods x conditions heatmap beside bars for a few.

    plot_heatmap(cells, methods, conditions, path)           success_heatmap.png
    chosen_few(cells, methods, conditions)                   the rows the bars show

Each heatmap cell is a method's success rate in a condition (colour) with the rate and its
Wilson 95% interval written in ("84" over "[76, 90]"), so 15 or more rows stay readable at
one row each. Beside it, bars with the same intervals for a chosen few (``chosen_few``): the
raw policy, BYOVLA, the best row other than the oracle-edit ones (by mean rate over the
distraction conditions, the non-nominal ones), and the everything-edited-perfectly oracle
row, those that exist.
"""

from __future__ import annotations

import numpy as np

from byovla_jax.benchmark.methods import CANDIDATE_LABELS, METHOD_LABELS

ORACLE_ROWS = ("byovla_oracle_edit", "byovla_nosens_oracle_edit")
ANCHORS = ("vla", "byovla")


def _label(method: str) -> str:
    return METHOD_LABELS.get(method, CANDIDATE_LABELS.get(method, method))


def chosen_few(cells, methods, conditions) -> list[str]:
    """The bars' rows (see the module docstring), in the order of ``methods``."""
    by = {(c["method"], c["condition"]): c["rate"] for c in cells}
    hard = [c for c in conditions if c != "nominal"] or list(conditions)
    others = [m for m in methods if m not in ANCHORS and m not in ORACLE_ROWS]
    best = max(others, key=lambda m: np.mean([by[m, c] for c in hard]), default=None)
    want = {*ANCHORS, best, "byovla_nosens_oracle_edit"}
    return [m for m in methods if m in want]


def plot_heatmap(cells, methods, conditions, path) -> None:
    """Writes the heatmap and the chosen bars (PNG at ``path``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(c["method"], c["condition"]): c for c in cells}
    rate = np.array([[by[m, c]["rate"] for c in conditions] for m in methods]) * 100
    few = chosen_few(cells, methods, conditions)
    height = 1.0 + 0.32 * len(methods)
    fig, (ax, bars) = plt.subplots(
        1,
        2,
        figsize=(3.2 + 1.1 * len(conditions) + 1.0 * len(conditions), height),
        gridspec_kw={"width_ratios": [len(conditions) + 2.5, len(conditions)]},
    )
    image = ax.imshow(rate, cmap="RdYlGn", vmin=0, vmax=100, aspect="auto")
    for i, m in enumerate(methods):
        for j, c in enumerate(conditions):
            cell = by[m, c]
            lo, hi = 100 * cell["ci_low"], 100 * cell["ci_high"]
            text = f"{rate[i, j]:.0f}\n[{lo:.0f}, {hi:.0f}]"
            ax.text(j, i, text, ha="center", va="center", fontsize=6, linespacing=0.95)
    ax.set_xticks(range(len(conditions)), [c.capitalize() for c in conditions], fontsize=7)
    ax.set_yticks(range(len(methods)), [_label(m) for m in methods], fontsize=7)
    ax.tick_params(length=0)
    n = "/".join(map(str, sorted({c["trials"] for c in cells})))
    ax.set_title(f"Success (%), {n} trials per cell, [95% Wilson CI]", fontsize=8)
    fig.colorbar(image, ax=ax, fraction=0.04, pad=0.02).ax.tick_params(labelsize=6)
    _bars(bars, by, few, conditions)
    fig.tight_layout()
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)


def _bars(ax, by, few, conditions) -> None:
    width = 0.8 / max(1, len(few))
    for i, m in enumerate(few):
        x = np.arange(len(conditions)) + (i - (len(few) - 1) / 2) * width
        r = np.array([by[m, c]["rate"] for c in conditions]) * 100
        lo = np.maximum(r - np.array([by[m, c]["ci_low"] for c in conditions]) * 100, 0)
        hi = np.maximum(np.array([by[m, c]["ci_high"] for c in conditions]) * 100 - r, 0)
        ax.bar(x, np.maximum(r, 0.8), width * 0.95, yerr=[lo, hi], capsize=1.5, label=_label(m))
    ax.set_xticks(range(len(conditions)), [c.capitalize() for c in conditions], fontsize=7)
    ax.set_ylim(0, 105)
    ax.set_ylabel("Success rate (%)", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.spines[["top", "right"]].set_visible(False)
    ax.set_title("A chosen few", fontsize=8)
    ax.legend(fontsize=6, frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
