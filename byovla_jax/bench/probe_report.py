"""Probe benchmark outputs: ratios and fits per model, the printed table, the figure."""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

TARGET_R, TARGET_K = 5, 5
# The benchmark's targets, as ratios within one run.
TARGETS = {
    "probe_over_limit_<=1.1": ("probe_over_limit", "<=", 1.1),
    "release_over_probe_>=6": ("release_over_probe", ">=", 6.0),
    "step_over_limit_<=2.5": ("step_over_limit", "<=", 2.5),
    "limit_over_matmul_>=0.75": ("limit_over_matmul", ">=", 0.75),
}


def _targets(ratios: dict[str, float | None]) -> dict[str, bool | None]:
    out = {}
    for name, (key, op, bound) in TARGETS.items():
        v = ratios.get(key)
        out[name] = None if v is None else (v <= bound if op == "<=" else v >= bound)
    return out


def _ratios_by(recs, ratio) -> dict[str, float | None]:
    """The target ratios at R = K = 5 with ``ratio(a, b)`` of two records' times."""
    best = {(r["measure"], r["R"], r["K"]): r for r in recs}
    lim = best.get(("limit", TARGET_R, None))
    pr = best.get(("probe", TARGET_R, TARGET_K))
    rel = best.get(("release", TARGET_R, TARGET_K))
    step = best.get(("step", TARGET_R, TARGET_K))
    mm = best.get(("matmul", None, None))

    def of(a, b):
        return ratio(a, b) if a and b else None

    rate = None
    if lim and mm and lim.get("flops") and mm.get("flops"):
        rate = lim["flops"] / mm["flops"] * of(mm, lim)  # (flops / s) over (flops / s)
    return {
        "probe_over_limit": of(pr, lim),
        "release_over_probe": of(rel, pr),
        "step_over_limit": of(step, lim),
        "limit_over_matmul": rate,
    }


def _min_ratios(recs) -> dict[str, float | None]:
    """The ratios from each measurement's fastest run (``min_s``): on a loaded shared machine
    the minima are the runs least slowed by other work, a check on the medians."""
    return _ratios_by(recs, lambda a, b: a["min_s"] / b["min_s"])


def _paired_ratios(recs) -> dict[str, float | None]:
    """The median over timed rounds of each round's ratio: the two measurements of a round
    ran seconds apart, so a machine whose speed drifts between rounds cancels out."""
    return _ratios_by(recs, lambda a, b: float(np.median(np.divide(a["times_s"], b["times_s"]))))


def _step_summary(recs, limits: dict[int, float]) -> dict[str, Any] | None:
    step = next((r for r in recs if r["measure"] == "step"), None)
    if step is None:
        return None
    lim = limits.get(step["R"])
    stages = step.get("stages_s", {})
    return {
        "R": step["R"],
        "K": step["K"],
        "median_s": step["median_s"],
        "over_limit": step["median_s"] / lim if lim else None,
        "stages_s": stages,
        "stages_over_limit": {k: v / lim for k, v in stages.items()} if lim else None,
        "search_tau": step.get("search_tau"),
        "candidates_per_call": step.get("candidates_per_call"),
        "colours_tried": step.get("colours_tried"),
        "search_outcomes": step.get("search_outcomes"),
    }


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Ratios and fits per model: probe vs release / limit, linearity in R, flatness in K."""
    return {
        name: _model_summary([r for r in records if r["model"] == name])
        for name in dict.fromkeys(r["model"] for r in records)
    }


def _model_summary(recs: list[dict[str, Any]]) -> dict[str, Any]:
    get = {(r["measure"], r["R"], r["K"]): r["median_s"] for r in recs}
    table = _probe_table(recs, get)
    ks = sorted(t["K"] for t in table if t["R"] == TARGET_R)
    flat = None
    if len(ks) >= 2:
        flat = get[("probe", TARGET_R, ks[-1])] / get[("probe", TARGET_R, ks[0])]
    per = {
        m: next((r["per_colour_s"] for r in recs if r["measure"] == m), None)
        for m in ("colours", "colours_batched", "release_colours")
    }
    target = next((t for t in table if (t["R"], t["K"]) == (TARGET_R, TARGET_K)), None)
    limits = {r["R"]: r["median_s"] for r in recs if r["measure"] == "limit"}
    matmul = next((r.get("gflops") for r in recs if r["measure"] == "matmul"), None)
    lim_rec = next(
        (r for r in recs if r["measure"] == "limit" and r["R"] == TARGET_R),
        next((r for r in recs if r["measure"] == "limit"), None),
    )
    limit_gflops = lim_rec.get("gflops") if lim_rec else None
    step = _step_summary(recs, limits)
    ratios = {
        "probe_over_limit": target["probe_over_limit"] if target else None,
        "release_over_probe": target["release_over_probe"] if target else None,
        "step_over_limit": step["over_limit"] if step else None,
        "limit_over_matmul": limit_gflops / matmul if limit_gflops and matmul else None,
    }
    speedup = None
    if per["release_colours"] and per["colours"]:
        speedup = per["release_colours"] / per["colours"]
    return {
        "limit_gflops": limit_gflops,
        "limit_gflops_at_R": lim_rec["R"] if lim_rec else None,
        "matmul_gflops": matmul,
        "ratios": ratios,
        "ratios_of_minima": _min_ratios(recs),
        "ratios_paired": _paired_ratios(recs),
        "probe_breakdown_s": _breakdown(target, get),
        "table": table,
        "linear_fit_in_R": _linear_fits(table),
        "probe_K_max_over_K_min_at_R5": flat,
        "colour_search_per_colour_s": per,
        "colour_speedup": speedup,
        "step": step,
        "target": target,
        "targets_met": _targets(ratios),
    }


def _probe_table(recs, get) -> list[dict[str, Any]]:
    """One row per probe measurement: its time beside the limit's and the release's."""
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
    return table


def _linear_fits(table) -> dict[str, dict[str, float]]:
    """Per K (with two or more R): the least-squares line of probe time over R."""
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
    return fits


def _breakdown(target, get) -> dict[str, float] | None:
    """The probe's time at R = K = 5 in pieces (None unless its pieces were measured)."""
    pieces = {m: get.get((m, TARGET_R, TARGET_K)) for m in ("probe_perturb", "probe_head")}
    if not (target and all(pieces.values()) and target["limit_s"]):
        return None
    # The probe's own transformer pass (prefix shared) where measured, else the limit.
    passes = get.get(("probe_transformer", TARGET_R, TARGET_K)) or target["limit_s"]
    return {
        "limit": target["limit_s"],
        "transformer": passes,
        "head": pieces["probe_head"],
        "perturb": pieces["probe_perturb"],
        "rest": target["probe_s"] - passes - sum(pieces.values()),
    }


def _fmt(v, width: int = 9) -> str:
    return f"{v:{width}.4f}" if v is not None else " " * (width - 1) + "-"


# The table's columns: headers, widths, and the summary keys of the timed columns.
_COLUMNS = (
    "R",
    "K",
    "limit s",
    "limit+T5 s",
    "probe s",
    "release s",
    "probe/limit",
    "probe/limit+T5",
    "release/probe",
    "traces",
)
_WIDTHS = (3, 3, 9, 11, 9, 10, 12, 15, 14, 7)
_KEYS = (
    "limit_s",
    "limit_t5_s",
    "probe_s",
    "release_s",
    "probe_over_limit",
    "probe_over_limit_t5",
    "release_over_probe",
)


def _print_times(s: dict[str, Any]) -> None:
    """One model's (R, K) table: seconds, ratios and new traces per row."""
    print(" ".join(f"{c:>{w}}" for c, w in zip(_COLUMNS, _WIDTHS, strict=True)))
    for t in s["table"]:
        vals = [_fmt(t.get(k), w) for k, w in zip(_KEYS, _WIDTHS[2:9], strict=True)]
        print(f"{t['R']:>3} {t['K']:>3} " + " ".join(vals) + f" {t['new_traces']:>7}")


def _print_search_and_step(s: dict[str, Any]) -> None:
    """One model's colour search, limit and full-step lines."""
    c = s["colour_search_per_colour_s"]
    print(
        f"colour search, s per colour: one per call {c['colours']}, "
        f"batched {c['colours_batched']}, release {c['release_colours']}"
    )
    print(f"colour search speed-up (one per call vs release): {s['colour_speedup']}")
    print(
        f"limit GFLOP/s {s['limit_gflops']} (R={s['limit_gflops_at_R']}), "
        f"f32 matmul GFLOP/s {s['matmul_gflops']}"
    )
    st = s["step"]
    if st:
        stages = ", ".join(f"{k} {v:.4f}" for k, v in st["stages_s"].items())
        print(
            f"full BYOVLA step (probe + edits + act): {st['median_s']:.4f} s "
            f"= {_fmt(st['over_limit'], 0).strip()} x limit; stages (s): "
            + stages
            + f"; colours tried {st['colours_tried']}"
        )
    if s["probe_breakdown_s"]:
        parts = ", ".join(f"{k} {v:.4f}" for k, v in s["probe_breakdown_s"].items())
        print(f"probe at R={TARGET_R}, K={TARGET_K} (s): " + parts)


def _print_ratios(s: dict[str, Any]) -> None:
    """One model's ratio lines, K-flatness and the targets met."""
    for label, key in (
        ("ratios (medians)", "ratios"),
        ("ratios (minima)", "ratios_of_minima"),
        ("ratios (paired by round)", "ratios_paired"),
    ):
        print(f"{label}: " + ", ".join(f"{k} {_fmt(v, 0).strip()}" for k, v in s[key].items()))
    print(f"probe K-flatness (K max / K min at R={TARGET_R}): {s['probe_K_max_over_K_min_at_R5']}")
    print(f"targets: {s['targets_met']}")


def print_table(summary: dict[str, Any]) -> None:
    """Prints each model's summary (``summarise``'s): the (R, K) table of seconds and
    ratios, the colour search, the full step and the targets."""
    for name, s in summary.items():
        print(f"\n== {name} ==")
        _print_times(s)
        _print_search_and_step(s)
        _print_ratios(s)


def plot(records: list[dict[str, Any]], path: pathlib.Path) -> None:
    """Seconds against R and against K for each model (probe, release, limits), at ``path``."""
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
