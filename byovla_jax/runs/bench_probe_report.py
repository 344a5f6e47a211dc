"""Probe benchmark outputs: ratios and fits per model, the printed table, the figure."""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

TARGET_R, TARGET_K = 5, 5



def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Ratios and fits per model: probe vs release / limit, linearity in R, flatness in K."""
    out: dict[str, Any] = {}
    for name in dict.fromkeys(r["model"] for r in records):
        recs = [r for r in records if r["model"] == name]
        get = {(r["measure"], r["R"], r["K"]): r["median_s"] for r in recs}
        table = []
        for r in recs:
            if r["measure"] != "probe":
                continue
            lim, rel = get.get(("limit", r["R"], None)), get.get(("release", r["R"], r["K"]))
            lim_t5 = get.get(("limit_t5", r["R"], None))
            table.append(
                {
                    "R": r["R"],
                    "K": r["K"],
                    "probe_s": r["median_s"],
                    "limit_s": lim,
                    "limit_t5_s": lim_t5,
                    "release_s": rel,
                    "probe_over_limit": r["median_s"] / lim if lim else None,
                    "probe_over_limit_t5": r["median_s"] / lim_t5 if lim_t5 else None,
                    "release_over_probe": rel / r["median_s"] if rel else None,
                    "new_traces": r["new_traces"],
                }
            )
        fits = {}
        for k in sorted({t["K"] for t in table}):
            pts = sorted((t["R"], t["probe_s"]) for t in table if t["K"] == k)
            if len(pts) >= 2:
                x, y = np.array(pts, float).T
                slope, icpt = np.polyfit(x, y, 1)
                resid = y - (slope * x + icpt)
                fits[str(k)] = {
                    "slope_s_per_region": slope,
                    "intercept_s": icpt,
                    "max_rel_residual": float(np.max(np.abs(resid) / y)),
                }
        ks = sorted(t["K"] for t in table if t["R"] == TARGET_R)
        flat = None
        if len(ks) >= 2:
            flat = get[("probe", TARGET_R, ks[-1])] / get[("probe", TARGET_R, ks[0])]
        per = {
            m: next((r["per_colour_s"] for r in recs if r["measure"] == m), None)
            for m in ("colours", "release_colours")
        }
        target = next((t for t in table if (t["R"], t["K"]) == (TARGET_R, TARGET_K)), None)
        out[name] = {
            "table": table,
            "linear_fit_in_R": fits,
            "probe_K_max_over_K_min_at_R5": flat,
            "colour_search_per_colour_s": per,
            "colour_speedup": per["release_colours"] / per["colours"]
            if all(per.values())
            else None,
            "step": next(
                (
                    {"R": r["R"], "K": r["K"], "median_s": r["median_s"]}
                    for r in recs
                    if r["measure"] == "step"
                ),
                None,
            ),
            "target": target,
            "targets_met": None
            if target is None or target["release_over_probe"] is None
            else {
                "release_over_probe_>=5": target["release_over_probe"] >= 5,
                "probe_over_limit_<=1.3": target["probe_over_limit"] <= 1.3,
            },
        }
    return out


def _fmt(v, width: int = 9) -> str:
    return f"{v:{width}.4f}" if v is not None else " " * (width - 1) + "-"


def print_table(summary: dict[str, Any]) -> None:
    cols = (
        "R", "K", "limit s", "limit+T5 s", "probe s", "release s", "probe/limit",
        "probe/limit+T5", "release/probe", "traces",
    )  # fmt: skip
    widths = (3, 3, 9, 11, 9, 10, 12, 15, 14, 7)
    keys = (
        "limit_s", "limit_t5_s", "probe_s", "release_s", "probe_over_limit",
        "probe_over_limit_t5", "release_over_probe",
    )  # fmt: skip
    for name, s in summary.items():
        print(f"\n== {name} ==")
        print(" ".join(f"{c:>{w}}" for c, w in zip(cols, widths, strict=True)))
        for t in s["table"]:
            vals = [_fmt(t.get(k), w) for k, w in zip(keys, widths[2:9], strict=True)]
            print(f"{t['R']:>3} {t['K']:>3} " + " ".join(vals) + f" {t['new_traces']:>7}")
        c = s["colour_search_per_colour_s"]
        print(
            f"colour search, s per colour: batched {c['colours']}, release {c['release_colours']}"
        )
        print(f"colour search speed-up: {s['colour_speedup']}")
        print(f"full BYOVLA step (probe + edits): {s['step']}")
        print(
            f"probe K-flatness (K max / K min at R={TARGET_R}): {s['probe_K_max_over_K_min_at_R5']}"
        )
        print(f"targets: {s['targets_met']}")


def plot(records: list[dict[str, Any]], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["model"] for r in records))
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 3.6 * len(names)), squeeze=False)
    for row, name in zip(axes, names, strict=True):
        recs = [r for r in records if r["model"] == name]
        for measure, style in (("probe", "-o"), ("release", "--s")):
            for k in sorted({r["K"] for r in recs if r["measure"] == measure}):
                pts = sorted(
                    (r["R"], r["median_s"]) for r in recs if r["measure"] == measure and r["K"] == k
                )
                if len(pts) > 1:
                    row[0].plot(*zip(*pts, strict=True), style, label=f"{measure} K={k}")
            pts = sorted(
                (r["K"], r["median_s"])
                for r in recs
                if r["measure"] == measure and r["R"] == TARGET_R
            )
            if len(pts) > 1:
                row[1].plot(*zip(*pts, strict=True), style, label=f"{measure} R={TARGET_R}")
        for measure, style, label in (
            ("limit", ":k", "limit (R+1 passes)"),
            ("limit_t5", "-.k", "limit, T5 per row"),
        ):
            lim = sorted((r["R"], r["median_s"]) for r in recs if r["measure"] == measure)
            if lim:
                row[0].plot(*zip(*lim, strict=True), style, label=label)
        row[0].set(
            xlabel="regions R", ylabel="seconds (median)", title=f"{name}: time vs R", yscale="log"
        )
        row[1].set(
            xlabel="samples K", ylabel="seconds (median)", title=f"{name}: time vs K", yscale="log"
        )
        for ax in row:
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
