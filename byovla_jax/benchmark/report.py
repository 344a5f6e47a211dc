"""The benchmark's outputs: the Markdown tables, McNemar tests, the bar chart, the example frame."""

from __future__ import annotations

import hashlib
import json
import pathlib
import subprocess

import numpy as np

from byovla_jax.benchmark.heatmap import plot_heatmap
from byovla_jax.benchmark.methods import METHOD_LABELS, VARIANTS
from byovla_jax.benchmark.removal_summary import format_summary, plot_scatter
from byovla_jax.stats import mcnemar_exact


def example_record(method, condition, image, edited, report, localizer, instruction) -> dict:
    """The example figure's record of one probed frame: the frame (as the localizer got it,
    e.g. carrying its simulator state), its edit, and the per-region Delta map."""
    regions = {r.name: r for r in localizer.localize(image, instruction)}
    image = np.asarray(image)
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
# Statistics and provenance


PLUS_PAIRS = tuple(
    (m, other)
    for m in ("byovla_plus", "byovla_plus_group", "byovla_plus_recolour")
    for other in ("byovla_shade", "byovla_oracle_edit", "byovla_nosens_oracle_edit")
) + (("byovla_plus", "byovla_plus_group"), ("byovla_plus", "byovla_plus_recolour"))


def paired_tests(episodes: dict, methods, conditions) -> list[dict]:
    """Exact McNemar tests on trial-paired outcomes.

    BYOVLA against the raw policy, BYOVLA\\Sens and GradCAM in every condition, the raw
    policy's nominal run against each distraction (the drop), and each declared variant
    (``methods.VARIANTS``) against BYOVLA and the raw policy, and the new probes' variants
    against ``PLUS_PAIRS`` (shading kept, the oracle rows, each other). ``episodes`` maps
    ``"method/condition"`` to per-episode records with a ``trial`` index.
    """

    def outcomes(m, c):
        return {e["trial"]: e["success"] for e in episodes.get(f"{m}/{c}", [])}

    pairs = [(("vla", "nominal"), ("vla", c)) for c in conditions if c != "nominal"]
    pairs += [
        (("byovla", c), (other, c))
        for c in conditions
        for other in ("vla", "byovla_nosens", "gradcam")
    ]
    # Each declared variant against BYOVLA and against the raw policy.
    pairs += [
        ((variant, c), (other, c))
        for c in conditions
        for variant in VARIANTS
        for other in ("byovla", "vla")
    ]
    # The new probes (v3 part 2) against the shading-keeping variant they build on, the
    # oracle rows and each other (what each probe adds).
    pairs += [((m, c), (other, c)) for c in conditions for m, other in PLUS_PAIRS]
    tests = []
    for (ma, ca), (mb, cb) in pairs:
        a, b = outcomes(ma, ca), outcomes(mb, cb)
        common = sorted(set(a) & set(b))
        if ma not in methods or mb not in methods or not common:
            continue
        r = mcnemar_exact([a[i] for i in common], [b[i] for i in common])
        tests.append({"a": f"{ma}/{ca}", "b": f"{mb}/{cb}", "pairs": len(common), **r})
    return tests


def format_tests(tests: list[dict]) -> str:
    """The paired tests of :func:`paired_tests` as a Markdown table: one row per comparison
    (its pairs, the discordant counts ``a_only``/``b_only`` and the exact McNemar p)."""
    lines = [
        "| comparison | pairs | only first succeeded | only second succeeded | exact McNemar p |",
        "|---|---|---|---|---|",
    ]
    for t in tests:
        lines.append(
            f"| {label(t['a'])} vs {label(t['b'])} | {t['pairs']} | {t['a_only']} | "
            f"{t['b_only']} | {t['p_value']:.3g} |"
        )
    return "\n".join(lines)


def label(cell: str) -> str:
    """A ``"method/condition"`` key as the tables print it: ``"BYOVLA (objects)"``."""
    m, c = cell.split("/")
    return f"{METHOD_LABELS.get(m, m)} ({c})"


def checkpoint_hash(path) -> str:
    """SHA-256 over a checkpoint folder's files (relative names and bytes, sorted)."""
    root = pathlib.Path(path)
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def git_commit(repo, path: str | None = None) -> str | None:
    """The checkout's commit (or the last commit that touched ``path``); None outside git."""
    cmd = ["git", "-C", str(repo), "log", "-1", "--format=%H"] + (["--", path] if path else [])
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


# --------------------------------------------------------------------------------------
# Outputs


def format_table(cells: list[dict], methods, conditions) -> str:
    """The results table in Markdown: one row per method, one column per condition, each
    cell ``rate [ci_low, ci_high] (successes/trials)`` (Wilson 95% interval). Every (method,
    condition) pair must have a cell (KeyError otherwise)."""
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


def decomposition(cells: list[dict], conditions) -> list[dict]:
    """BYOVLA's gap per distraction condition, split by the oracle-edit variants (points).

    gap = raw nominal - BYOVLA; editing = BYOVLA (oracle edit) - BYOVLA, the part an oracle
    edit of BYOVLA's own selection closes; selection = BYOVLA\\Sens (oracle edit) - BYOVLA
    (oracle edit), the part closed by oracle-editing every region instead; rest = raw
    nominal - BYOVLA\\Sens (oracle edit), what even that leaves. A condition lacking a cell
    is left out.
    """
    by = {(c["method"], c["condition"]): 100 * c["rate"] for c in cells}
    out = []
    for cond in conditions:
        keys = [
            ("vla", "nominal"),
            ("byovla", cond),
            ("byovla_oracle_edit", cond),
            ("byovla_nosens_oracle_edit", cond),
        ]
        if cond == "nominal" or any(k not in by for k in keys):
            continue
        nominal, byovla, oracle, everything = (by[k] for k in keys)
        out.append(
            {
                "condition": cond,
                "gap": nominal - byovla,
                "editing": oracle - byovla,
                "selection": everything - oracle,
                "rest": nominal - everything,
            }
        )
    return out


def format_decomposition(rows: list[dict]) -> str:
    """The decomposition as a Markdown table (points of success rate; shares of the gap)."""
    lines = [
        "| condition | gap (raw nominal - BYOVLA) | closed by oracle editing of BYOVLA's "
        "selection | closed by oracle-editing every region (selection) | left |",
        "|---|---|---|---|---|",
    ]

    def pts(x, gap):
        share = f" ({x / gap:.0%} of the gap)" if gap > 0 else ""
        return f"{x:+.0f}{share}"

    for r in rows:
        g = r["gap"]
        lines.append(
            f"| {r['condition']} | {g:+.0f} | {pts(r['editing'], g)} | "
            f"{pts(r['selection'], g)} | {pts(r['rest'], g)} |"
        )
    return "\n".join(lines)


def plot_bars(cells, methods, conditions, path):
    """Writes the success-rate bar chart (PNG at ``path``): one group of bars per condition,
    one bar per method, with its Wilson 95% interval as error bars and its rate (%) above it;
    the legend sits below the axes."""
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
        "byovla_tau_cal": "#17becf",
        "byovla_support_relevant": "#8c564b",
        "byovla_shade": "#aec7e8",
        "byovla_oracle_edit": "#e377c2",
        "byovla_nosens_oracle_edit": "#f7b6d2",
        "byovla_plus": "#d62728",
        "byovla_plus_group": "#ff9896",
        "byovla_plus_recolour": "#bcbd22",
    }
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(conditions) * max(1, len(methods)) / 3, 3.2))
    width = 0.8 / len(methods)
    for i, m in enumerate(methods):
        x = np.arange(len(conditions)) + (i - (len(methods) - 1) / 2) * width
        rate = np.array([by[m, c]["rate"] for c in conditions]) * 100
        lo = np.maximum(rate - np.array([by[m, c]["ci_low"] for c in conditions]) * 100, 0)
        hi = np.maximum(np.array([by[m, c]["ci_high"] for c in conditions]) * 100 - rate, 0)
        ax.bar(
            x,
            np.maximum(rate, 0.8),  # a 0% bar stays visible as a sliver
            width * 0.95,
            yerr=[lo, hi],
            capsize=2,
            label=METHOD_LABELS.get(m, m),
            color=colours.get(m, None),
            edgecolor="black",
            linewidth=0.5,
        )
        for xi, r, h in zip(x, rate, hi, strict=True):
            ax.text(xi, r + h + 1.5, f"{r:.0f}", ha="center", va="bottom", fontsize=5.5)
    ax.set_xticks(np.arange(len(conditions)))
    ax.set_xticklabels([c.capitalize() for c in conditions])
    ax.set_ylabel("Success rate (%)")
    ax.set_ylim(0, 112)
    n = sorted({c["trials"] for c in cells})
    ax.set_title(f"Kitchenette, {'/'.join(map(str, n))} trials per bar (95% Wilson CI)", fontsize=9)
    ax.spines[["top", "right"]].set_visible(False)
    # below the axes, so that no bar hides under it whatever the number of methods
    ax.legend(
        fontsize=7,
        frameon=False,
        ncol=min(len(methods), 5),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
    )
    fig.tight_layout()
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)


def plot_example(example: dict, path):
    """Writes the example figure (PNG at ``path``) of an :func:`example_record`: the
    original frame, its per-region Delta map in mm (each kind's tau marked on the colour
    bar; pixels in no region in green) and the edited frame. An empty ``example`` (no
    method probed a frame) gives a placeholder figure."""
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
    from matplotlib.patches import Patch

    cmap = plt.get_cmap("magma").with_extremes(bad="#7fbf7f")  # pixels in no region
    taus_mm = [r["tau"] * 1000 for r in example["regions"] if r.get("tau") is not None]
    finite = example["delta"][np.isfinite(example["delta"])] * 1000
    top = max([*taus_mm, *finite.tolist(), 1e-6]) * 1.05  # every tau on the colour scale
    im = axes[1].imshow(
        np.ma.masked_invalid(example["delta"] * 1000), cmap=cmap, vmin=0.0, vmax=top
    )
    axes[1].set_title("per-region Delta (mm)", fontsize=9)
    bar = fig.colorbar(im, ax=axes[1], fraction=0.046)
    for r in example["regions"]:  # the threshold of each kind on the colour scale
        if r.get("tau") is not None:
            bar.ax.axhline(r["tau"] * 1000, color="cyan", linewidth=1.2)
    taus = sorted({(r["kind"], r["tau"]) for r in example["regions"] if r.get("tau") is not None})
    handles = [Patch(color="#7fbf7f", label="not a region")]
    handles += [Patch(color="cyan", label=f"tau {k}: {t * 1000:g} mm") for k, t in taus]
    axes[1].legend(handles=handles, fontsize=6, loc="lower center", bbox_to_anchor=(0.5, -0.32))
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
    fig.savefig(path, dpi=120, bbox_inches="tight")  # the legend sits below the axes
    plt.close(fig)


def write_outputs(results: dict, output_dir, example: dict | None = None) -> str:
    """results.md and the figures from a results dict (what ``replot`` reads back)."""
    out = pathlib.Path(output_dir)
    cells, methods, conditions = results["results"], results["methods"], results["conditions"]
    table = format_table(cells, methods, conditions)
    tests = results.get("paired_tests") or []
    md = table + "\n"
    if tests:
        md += "\nPaired comparisons (same trials):\n\n" + format_tests(tests) + "\n"
    parts = decomposition(cells, conditions)
    if parts:
        md += (
            "\nBYOVLA's gap to the raw policy's nominal success, decomposed with the oracle "
            "editor (percentage points; editing + selection + left = gap):\n\n"
            + format_decomposition(parts)
            + "\n"
        )
    removal = results.get("removal")
    if removal is not None:
        md += (
            "\nDoes the probe measure what matters? Regions of the distraction conditions' "
            "first frames (then of later frames of the raw policy's episodes, and every "
            "frame's object regions as one set): probe Delta against the removal Delta (the "
            "region removed, or the surface in its nominal look); selections scored against "
            "removal Delta >= tau:"
            "\n\n" + format_summary(removal["summary"]) + "\n"
        )
        plot_scatter(removal["rows"], out / "delta_scatter.png")
    (out / "results.md").write_text(md)
    plot_bars(cells, methods, conditions, out / "success_rates.png")
    plot_heatmap(cells, methods, conditions, out / "success_heatmap.png")
    plot_example(example or {}, out / "example_frames.png")
    return table


def replot(output_dir) -> str:
    """Redraws results.md and the figures of a finished run from its saved results."""
    out = pathlib.Path(output_dir)
    f = out / "results.json"
    if not f.is_file():
        raise FileNotFoundError(f"no results.json in {out}; run the evaluation first")
    results = json.loads(f.read_text())
    example = {}
    if (out / "example.npz").is_file() and results.get("example_regions"):
        first = next(iter(results["episodes"]), "byovla/objects").split("/")
        with np.load(out / "example.npz") as z:
            example = {k: z[k] for k in ("image", "edited", "delta")}
        example.update(
            regions=results["example_regions"],
            method=results.get("example_method", first[0]),
            condition=results.get("example_condition", first[1]),
            instruction=results.get("example_instruction", ""),
        )
    return write_outputs(results, out, example)


README_START = "<!-- kitchenette-table:start (generated from experiments/results/kitchenette) -->"
README_END = "<!-- kitchenette-table:end -->"


def update_readme(readme, results: dict) -> None:
    """Replaces the README's generated block (between the two markers) with the run's one
    results table (success rate per method and condition, Wilson 95% intervals) and a line
    that points to ``results.md`` for the paired McNemar tests and the removal analysis."""
    path = pathlib.Path(readme)
    text = path.read_text()
    if README_START not in text or README_END not in text:
        raise ValueError(f"{path} has no generated-table markers ({README_START} ... {README_END})")
    cells, methods, conditions = results["results"], results["methods"], results["conditions"]
    tests = results.get("paired_tests") or []
    block = "\n".join(
        [
            README_START,
            "",
            format_table(cells, methods, conditions),
            "",
            "Success rate [95% Wilson interval] (successes/trials); trial i is the same scene",
            f"in every cell. The exact McNemar p of the {len(tests)} paired comparisons, the gap",
            "decomposition and the removal analysis are in",
            "[`results.md`](experiments/results/kitchenette/results.md).",
            "",
            f"(code {str(results.get('code_commit'))[:10]}, protocol "
            f"{str(results.get('protocol_commit'))[:10]}, policy sha256 "
            f"{str(results.get('checkpoint_sha256'))[:12]}, {results['seconds'] / 60:.1f} min)",
            "",
            README_END,
        ]
    )
    head, rest = text.split(README_START, 1)
    path.write_text(head + block + rest.split(README_END, 1)[1])
