"""Summaries and plots of sweep and benchmark results (used by the notebook and scripts).

- Sweep rows (``results.py``) -> Delta per region kind, grid heat maps (regions named
  ``r{i}c{j}`` by the grid localizer), an episode x region matrix.
- Benchmark results JSON -> a success-rate table with Wilson 95% intervals. The loader
  is tolerant: a list of ``{method, condition, successes, trials}``, the same under a
  ``"results"`` key, or per-episode rows ``{method, condition, success: bool}``.
- One frame's regions and Deltas -> a heat map over the image (``run_byovla.py``).

Plots use matplotlib's Agg backend and return the figure; callers save it.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from byovla_jax.stats import wilson_interval
from byovla_jax.types import Region

_GRID_NAME = re.compile(r"^r(\d+)c(\d+)$")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def finite_deltas(rows: Sequence[dict[str, Any]], kind: str | None = None) -> np.ndarray:
    """float64[N]: the finite Deltas of the rows (of one region kind, when given)."""
    vals = [r["delta"] for r in rows if (kind is None or r["kind"] == kind)]
    arr = np.asarray([np.nan if v is None else v for v in vals], dtype=np.float64)
    return arr[np.isfinite(arr)]


def grid_heatmap(rows: Sequence[dict[str, Any]]) -> np.ndarray | None:
    """float64[rows, cols]: mean Delta per grid cell, or None when no row is a grid cell."""
    cells: dict[tuple[int, int], list[float]] = defaultdict(list)
    for r in rows:
        m = _GRID_NAME.match(str(r["region"]))
        if m and r["delta"] is not None and math.isfinite(r["delta"]):
            cells[int(m.group(1)), int(m.group(2))].append(float(r["delta"]))
    if not cells:
        return None
    n_rows = 1 + max(i for i, _ in cells)
    n_cols = 1 + max(j for _, j in cells)
    out = np.full((n_rows, n_cols), np.nan)
    for (i, j), v in cells.items():
        out[i, j] = float(np.mean(v))
    return out


def episode_region_matrix(
    rows: Sequence[dict[str, Any]],
) -> tuple[list[tuple[str, int, int]], list[str], np.ndarray]:
    """(frames, regions, float64[F, R]) of Deltas; NaN where a region was not probed."""
    frames = sorted({(str(r["dataset"]), int(r["episode"]), int(r["step"])) for r in rows})
    regions = sorted({str(r["region"]) for r in rows})
    fi = {f: i for i, f in enumerate(frames)}
    ri = {g: j for j, g in enumerate(regions)}
    mat = np.full((len(frames), len(regions)), np.nan)
    for r in rows:
        d = r["delta"]
        mat[fi[str(r["dataset"]), int(r["episode"]), int(r["step"])], ri[str(r["region"])]] = (
            np.nan if d is None else d
        )
    return frames, regions, mat


def load_benchmark(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Benchmark results as ``[{method, condition, successes, trials, rate, low, high}]``.

    Accepts a list of aggregate entries ``{method, condition, successes, trials}``, the
    same list under a top-level ``"results"`` key, or per-episode entries with a boolean
    ``success`` (aggregated here). Entries lacking ``method`` are skipped; a missing
    ``condition`` reads as "default".
    """
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if isinstance(data, dict):
        data = data.get("results", data.get("rows", []))
    if not isinstance(data, list):
        got = type(data).__name__
        raise ValueError(f"{os.fspath(path)}: expected a list of results, got {got}")
    agg: dict[tuple[str, str], list[int]] = {}
    for e in data:
        if not isinstance(e, dict) or "method" not in e:
            continue
        k = (str(e["method"]), str(e.get("condition", "default")))
        s_t = agg.setdefault(k, [0, 0])
        if "successes" in e and "trials" in e:
            s_t[0] += int(e["successes"])
            s_t[1] += int(e["trials"])
        elif "success" in e:
            s_t[0] += int(bool(e["success"]))
            s_t[1] += 1
    out = []
    for (method, condition), (s, t) in sorted(agg.items()):
        low, high = wilson_interval(s, t) if t > 0 else (0.0, 1.0)
        out.append(
            dict(
                method=method,
                condition=condition,
                successes=s,
                trials=t,
                rate=s / t if t else float("nan"),
                low=low,
                high=high,
            )
        )
    return out


def success_table(entries: Sequence[dict[str, Any]]) -> str:
    """A Markdown table: one row per method, one column per condition ("rate (s/t)")."""
    methods = sorted({e["method"] for e in entries})
    conditions = sorted({e["condition"] for e in entries})
    cell = {(e["method"], e["condition"]): e for e in entries}
    lines = ["| method | " + " | ".join(conditions) + " |", "|---" * (len(conditions) + 1) + "|"]
    for m in methods:
        parts = []
        for c in conditions:
            e = cell.get((m, c))
            parts.append("-" if e is None else f"{e['rate']:.2f} ({e['successes']}/{e['trials']})")
        lines.append(f"| {m} | " + " | ".join(parts) + " |")
    return "\n".join(lines)


def plot_delta_distributions(
    rows: Sequence[dict[str, Any]], taus: dict[str, dict[str, float | None]] | None = None
):
    """Histograms of Delta per region kind, with vertical lines at each tau.

    Args:
      rows: sweep rows.
      taus: {rule name: {kind: tau}} e.g. {"quartile": {"object": 0.004}, "conformal": ...}.
    """
    plt = _plt()
    kinds = sorted({r["kind"] for r in rows}) or ["object"]
    fig, axes = plt.subplots(1, len(kinds), figsize=(5 * len(kinds), 3.5), squeeze=False)
    styles = {"quartile": ("tab:red", "--"), "conformal": ("tab:green", "-")}
    for ax, kind in zip(axes[0], kinds, strict=True):
        x = finite_deltas(rows, kind)
        positive = x[x > 0]
        if positive.size:
            lo, hi = positive.min(), positive.max()
            bins = np.geomspace(lo, hi * 1.0001, 30) if hi > lo else 10
            ax.hist(positive, bins=bins, color="tab:blue", alpha=0.7)
            if hi > lo:
                ax.set_xscale("log")
        for rule, per_kind in (taus or {}).items():
            t = (per_kind or {}).get(kind)
            if t is not None and math.isfinite(t) and t > 0:
                color, ls = styles.get(rule, ("k", ":"))
                ax.axvline(t, color=color, ls=ls, label=f"tau {rule} = {t:.3g}")
        zeros = int(np.sum(x == 0))
        ax.set_title(f"{kind}: n = {x.size}" + (f" ({zeros} zero)" if zeros else ""))
        ax.set_xlabel("Delta")
        ax.set_ylabel("regions")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save_figure(fig, path: str | os.PathLike, dpi: int = 120) -> None:
    """Writes a figure to a file and frees it."""
    fig.savefig(path, dpi=dpi)
    _plt().close(fig)


def plot_matrix(mat: np.ndarray, row_labels: Sequence[str], col_labels: Sequence[str], title: str):
    """A heat map of a 2-D array with labelled axes (NaN cells left blank)."""
    plt = _plt()
    h, w = mat.shape
    fig, ax = plt.subplots(figsize=(max(3.0, 0.5 * w + 2), max(2.5, 0.3 * h + 1.5)))
    im = ax.imshow(np.ma.masked_invalid(mat), cmap="magma", aspect="auto")
    ax.set_xticks(range(w), [str(c) for c in col_labels], rotation=60, fontsize=7)
    ax.set_yticks(range(h), [str(r) for r in row_labels], fontsize=7)
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="Delta")
    fig.tight_layout()
    return fig


def region_heatmap(
    shape: tuple[int, int], regions: Sequence[Region], deltas: Sequence[float | None]
) -> np.ndarray:
    """float32[H, W]: each pixel gets the largest Delta of the regions covering it (NaN: none)."""
    heat = np.full(shape, np.nan, dtype=np.float32)
    for region, d in zip(regions, deltas, strict=True):
        if d is None or not math.isfinite(d):
            continue
        m = region.mask
        heat[m] = np.where(np.isnan(heat[m]), d, np.maximum(heat[m], d))
    return heat


def plot_region_heatmap(
    image: np.ndarray, heat: np.ndarray, title: str = "", edited: np.ndarray | None = None
):
    """The frame, the per-region Delta map over it and (when given) the edited frame."""
    plt = _plt()
    n = 2 if edited is None else 3
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 4))
    axes[0].imshow(image)
    axes[0].set_title("frame")
    axes[1].imshow(image)
    im = axes[1].imshow(np.ma.masked_invalid(heat), cmap="magma", alpha=0.6)
    axes[1].set_title(title or "Delta per region")
    fig.colorbar(im, ax=axes[1], label="Delta", fraction=0.046)
    if edited is not None:
        axes[2].imshow(edited)
        axes[2].set_title("edited")
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig
