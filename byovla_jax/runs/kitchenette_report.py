"""The kitchenette evaluation's outputs: the Markdown table, the bar chart, the example frame."""

from __future__ import annotations

import numpy as np

METHOD_LABELS = {
    "vla": "Octo (raw)",
    "byovla": "BYOVLA",
    "byovla_nosens": "BYOVLA\\Sens",
    "byovla_full": "BYOVLA-Full",
    "gradcam": "GradCAM",
}


def example_record(method, condition, image, edited, report, localizer, instruction) -> dict:
    regions = {r.name: r for r in localizer.localize(image, instruction)}
    delta = np.full(image.shape[:2], np.nan, np.float32)
    items = []
    for r in report.regions:
        if r.name in regions and r.delta is not None:
            delta[regions[r.name].mask] = r.delta
            items.append(
                {"name": r.name, "kind": r.kind, "delta": r.delta, "tau": r.tau, "edited": r.edited}
            )
    return {
        "method": method,
        "condition": condition,
        "image": image,
        "edited": edited,
        "delta": delta,
        "regions": items,
        "instruction": instruction,
    }


# --------------------------------------------------------------------------------------
# Outputs


def format_table(cells: list[dict], methods, conditions) -> str:
    by = {(c["method"], c["condition"]): c for c in cells}
    head = "| method | " + " | ".join(conditions) + " |"
    lines = [head, "|" + "---|" * (len(conditions) + 1)]
    for m in methods:
        row = [
            f"{by[m, c]['rate']:.0%} [{by[m, c]['ci_low']:.0%}, {by[m, c]['ci_high']:.0%}] "
            f"({by[m, c]['successes']}/{by[m, c]['trials']})"
            for c in conditions
        ]
        lines.append(f"| {METHOD_LABELS.get(m, m)} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot_bars(cells, methods, conditions, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(c["method"], c["condition"]): c for c in cells}
    colours = {
        "vla": "#9e9e9e",
        "byovla": "#1f77b4",
        "byovla_nosens": "#ff7f0e",
        "byovla_full": "#2ca02c",
        "gradcam": "#9467bd",
    }
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(conditions) * max(1, len(methods)) / 3, 3.2))
    width = 0.8 / len(methods)
    for i, m in enumerate(methods):
        x = np.arange(len(conditions)) + (i - (len(methods) - 1) / 2) * width
        rate = np.array([by[m, c]["rate"] for c in conditions]) * 100
        lo = rate - np.array([by[m, c]["ci_low"] for c in conditions]) * 100
        hi = np.array([by[m, c]["ci_high"] for c in conditions]) * 100 - rate
        ax.bar(
            x,
            rate,
            width * 0.95,
            yerr=[lo, hi],
            capsize=2,
            label=METHOD_LABELS.get(m, m),
            color=colours.get(m, None),
            edgecolor="black",
            linewidth=0.5,
        )
    ax.set_xticks(np.arange(len(conditions)))
    ax.set_xticklabels([c.capitalize() for c in conditions])
    ax.set_ylabel("Success rate (%)")
    ax.set_ylim(0, 105)
    n = sorted({c["trials"] for c in cells})
    ax.set_title(f"Kitchenette, {'/'.join(map(str, n))} trials per bar (95% Wilson CI)", fontsize=9)
    ax.spines[["top", "right"]].set_visible(False)
    ax.legend(fontsize=7, frameon=False, ncol=min(len(methods), 3))
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_example(example: dict, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(9, 3.4))
    if not example:
        for a in axes:
            a.axis("off")
        axes[1].text(
            0.5,
            0.5,
            "no probed frame in this run\n(methods without a probe)",
            ha="center",
            va="center",
        )
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    axes[0].imshow(example["image"])
    axes[0].set_title("original", fontsize=9)
    im = axes[1].imshow(example["delta"] * 1000, cmap="magma")
    axes[1].set_title("per-region Delta (mm)", fontsize=9)
    fig.colorbar(im, ax=axes[1], fraction=0.046)
    axes[2].imshow(example["edited"])
    edited = [r["name"] for r in example["regions"] if r["edited"]]
    axes[2].set_title(f"edited ({', '.join(edited) or 'nothing'})", fontsize=7)
    for a in axes:
        a.axis("off")
    fig.suptitle(
        f"{METHOD_LABELS.get(example['method'])} / {example['condition']}: "
        f'"{example["instruction"]}"',
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
