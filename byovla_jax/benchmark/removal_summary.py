"""The removal analysis' summary, tables and figures (its rows: ``removal.py``).

``summarize(rows)``: per region kind ("object", "background") and "all", over the single
regions of the first frames (the keys of earlier runs): n, Spearman's rho of probe vs
removal Delta, and the probe's / GradCAM's / BYOVLA\\Sens's selection scores against
"removal Delta >= tau" (``stats.selection_scores``: precision, recall, agreement). Then
``"later_frames"``: the same groups on the later frames of the raw policy's episodes; and
``"object_sets"``, per frame ("first", "later", "all"): how many sets of all object regions
matter (removal Delta >= tau), how many matter when no member does, and the selection scores
of the probe on the union, of "any member probe-selected" and of GradCAM on the union.
Rows with ``plus_selected`` (runs since v3 part 2) add ``byovla_plus``'s probe ("plus"; for
sets, its group row and "plus_any_member": any member it edits).
Rows without a ``frame`` field are first-frame rows; rows with a non-finite Delta are left
out.

Figures: ``delta_scatter.png`` (first frames, probe against removal Delta) and
``removal_sets_frames.png`` (later frames; each set's removal Delta against its largest
member's).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from byovla_jax.stats import selection_scores, spearman

CONDITION_COLOURS = {"objects": "#1f77b4", "background": "#d62728", "support": "#2ca02c"}
FLOOR_MM = 1e-3  # Deltas below are drawn on the floor of the log axes


def _finite(rows):
    return [r for r in rows if np.isfinite(r["probe_delta"]) and np.isfinite(r["removal_delta"])]


def _frame(r) -> str:
    return r.get("frame", "first")


def _groups(rows: Sequence[dict]) -> dict:
    groups = {"all": list(rows)}
    for r in rows:
        groups.setdefault(r["kind"], []).append(r)
    out = {}
    for name, group in groups.items():
        truth = [r["removal_matters"] for r in group]
        out[name] = {
            "n": len(group),
            "matters": int(sum(truth)),
            "spearman": spearman(
                [r["probe_delta"] for r in group], [r["removal_delta"] for r in group]
            ),
            "probe": selection_scores([r["probe_selected"] for r in group], truth),
            "gradcam": selection_scores([r["gradcam_selected"] for r in group], truth),
            "all_regions": selection_scores([True] * len(group), truth),
            **_plus(group, truth, "plus_selected", "plus"),
        }
    return out


def _plus(group, truth, field: str, name: str) -> dict:
    """``byovla_plus``'s selection scores, for rows that have them (runs since v3 part 2)."""
    if not group or any(field not in r for r in group):
        return {}
    return {name: selection_scores([r[field] for r in group], truth)}


def _sets(group: Sequence[dict]) -> dict:
    truth = [r["removal_matters"] for r in group]
    return {
        "n": len(group),
        "matters": int(sum(truth)),
        "matters_without_member": sum(
            r["removal_matters"] and not r["member_matters"] for r in group
        ),
        "member_matters": sum(r["member_matters"] for r in group),
        "spearman": spearman(
            [r["probe_delta"] for r in group], [r["removal_delta"] for r in group]
        ),
        "probe": selection_scores([r["probe_selected"] for r in group], truth),
        "probe_any_member": selection_scores([r["member_probe_selected"] for r in group], truth),
        "gradcam": selection_scores([r["gradcam_selected"] for r in group], truth),
        **_plus(group, truth, "plus_selected", "plus"),
        **_plus(group, truth, "member_plus_selected", "plus_any_member"),
    }


def summarize(rows: Sequence[dict]) -> dict:
    """The summary of the module docstring."""
    rows = _finite(rows)
    single = [r for r in rows if r["kind"] != "object_set"]
    out = _groups([r for r in single if _frame(r) == "first"])
    later = [r for r in single if _frame(r) == "later"]
    if later:
        out["later_frames"] = _groups(later)
    sets = [r for r in rows if r["kind"] == "object_set"]
    if sets:
        by = {f: [r for r in sets if _frame(r) == f] for f in ("first", "later")}
        out["object_sets"] = {f: _sets(g) for f, g in {**by, "all": sets}.items() if g}
    return out


def _pct(x):
    return "n/a" if x is None else f"{x:.0%}"


def _rho(x):
    return "n/a" if x is None else f"{x:.2f}"


def _group_table(groups: dict) -> list[str]:
    lines = [
        "| regions | n | removal >= tau | Spearman (probe vs removal) | selector | precision | "
        "recall | agreement |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in groups.items():
        for sel, label in (
            ("probe", "probe"),
            ("gradcam", "GradCAM"),
            ("all_regions", "all"),
            ("plus", "BYOVLA+ probe"),
        ):
            if sel not in s:
                continue
            sc = s[sel]
            lines.append(
                f"| {name} | {s['n']} | {s['matters']} | {_rho(s['spearman'])} | {label} | "
                f"{_pct(sc['precision'])} | {_pct(sc['recall'])} | {_pct(sc['agreement'])} |"
            )
    return lines


def _set_table(sets: dict) -> list[str]:
    lines = [
        "| frames | sets | set removal >= tau | ... when no member's is | selector | precision "
        "| recall | agreement |",
        "|---|---|---|---|---|---|---|---|",
    ]
    selectors = (
        ("probe", "probe on the union"),
        ("probe_any_member", "probe, any member"),
        ("gradcam", "GradCAM on the union"),
        ("plus", "BYOVLA+ group row"),
        ("plus_any_member", "BYOVLA+, any member"),
    )
    for frame, s in sets.items():
        for sel, label in selectors:
            if sel not in s:
                continue
            sc = s[sel]
            lines.append(
                f"| {frame} | {s['n']} | {s['matters']} | {s['matters_without_member']} | "
                f"{label} | {_pct(sc['precision'])} | {_pct(sc['recall'])} | "
                f"{_pct(sc['agreement'])} |"
            )
    return lines


def format_summary(summary: dict) -> str:
    """The summary as Markdown: first frames (one row per kind and selector), then the later
    frames and the object sets when the run has them."""
    first = {k: v for k, v in summary.items() if k not in ("later_frames", "object_sets")}
    lines = _group_table(first)
    if "later_frames" in summary:
        lines += ["", "Later frames of the raw policy's episodes (the same scores):", ""]
        lines += _group_table(summary["later_frames"])
    if "object_sets" in summary:
        lines += [
            "",
            "All of a frame's object regions removed together (one set per frame "
            "with two or more):",
            "",
        ]
        lines += _set_table(summary["object_sets"])
    return "\n".join(lines)


def _save(fig, path) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_scatter(rows: Sequence[dict], path) -> None:
    """Saves ``scatter_figure(rows)`` and ``sets_frames_figure(rows)`` (beside it, as
    ``removal_sets_frames.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import pathlib

    _save(scatter_figure(rows), path)
    _save(sets_frames_figure(rows), pathlib.Path(path).with_name("removal_sets_frames.png"))


def _delta_panel(ax, group, x_key, y_key, title, xlabel, ylabel) -> None:
    """Log-log scatter of two Deltas (mm) coloured by condition, tau marked, y = x drawn."""
    for cond, colour in CONDITION_COLOURS.items():
        pts = [r for r in group if r["condition"] == cond]
        if pts:
            x = np.maximum([r[x_key] * 1000 for r in pts], FLOOR_MM)
            y = np.maximum([r[y_key] * 1000 for r in pts], FLOOR_MM)
            ax.scatter(x, y, s=9, alpha=0.6, color=colour, label=cond, linewidths=0)
    if group:
        tau = group[0]["tau"] * 1000
        ax.axvline(tau, color="grey", linestyle="--", linewidth=0.8)
        ax.axhline(tau, color="grey", linestyle="--", linewidth=0.8)
        ax.text(tau, FLOOR_MM, f" tau {tau:g} mm", fontsize=6, color="grey")
    else:
        ax.text(0.5, 0.5, "no rows in this run", ha="center", transform=ax.transAxes)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title} (n = {len(group)})", fontsize=9)
    top = max([10.0] + [max(r[x_key], r[y_key]) * 1000 for r in group])
    ax.plot([FLOOR_MM, top], [FLOOR_MM, top], color="black", linewidth=0.5, alpha=0.4)
    if group:
        ax.legend(fontsize=6, frameon=False)


def scatter_figure(rows: Sequence[dict]):
    """First frames: probe Delta against removal Delta (log-log), one panel per region kind."""
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r["kind"] != "object_set" and _frame(r) == "first"]
    kinds = [k for k in ("object", "background") if any(r["kind"] == k for r in rows)]
    fig, axes = plt.subplots(1, max(1, len(kinds)), figsize=(4.2 * max(1, len(kinds)), 3.8))
    for ax, kind in zip(np.atleast_1d(axes), kinds or ["object"], strict=False):
        group = [r for r in rows if r["kind"] == kind]
        _delta_panel(
            ax,
            group,
            "probe_delta",
            "removal_delta",
            f"{kind} regions",
            "probe Delta (mm)",
            "removal Delta (mm)",
        )
    fig.suptitle(
        "Does the probe measure what matters? (each dot: one region of a first frame)", fontsize=9
    )
    fig.tight_layout()
    return fig


def sets_frames_figure(rows: Sequence[dict]):
    """Later frames' regions (probe vs removal Delta) and every object set (its removal Delta
    against its largest member's: above tau with every member below is a set that matters
    when no member does)."""
    import matplotlib.pyplot as plt

    later = [r for r in rows if r["kind"] != "object_set" and _frame(r) == "later"]
    sets = [r for r in rows if r["kind"] == "object_set"]
    fig, axes = plt.subplots(1, 3, figsize=(12.6, 3.8))
    for ax, kind in zip(axes[:2], ("object", "background"), strict=True):
        group = [r for r in later if r["kind"] == kind]
        _delta_panel(
            ax,
            group,
            "probe_delta",
            "removal_delta",
            f"later frames, {kind}s",
            "probe Delta (mm)",
            "removal Delta (mm)",
        )
    _delta_panel(
        axes[2],
        sets,
        "max_member_removal_delta",
        "removal_delta",
        "object sets (first and later frames)",
        "largest member's removal Delta (mm)",
        "the set's removal Delta (mm)",
    )
    fig.suptitle("What matters later in the episode, and in sets", fontsize=9)
    fig.tight_layout()
    return fig
