"""A screening-split check of the reference editor: what it does with a reference taken
under another light, or by a camera moved a few pixels (issue 39).

    rows = check_trials(policy, range(10), variants())   # per trial, variant and region
    summary = summarize(rows)                              # per variant and region kind

Per SCREENING trial i (never the evaluation split) and distraction condition, the frame at
reset (``trials.trial_state("screening", i, 0, condition)``) is edited by the reference
editors with each reference variant (``variants``: the default ``reference(0)``, a training
scene without clutter; the same scene under another light; the same view moved by a few
pixels), on the oracle's true regions of the distraction: each distractor object
(``objects``: ``ReferenceObjectEditor``, OpenCV Telea as its fallback), the wall
(``background``) and the counter (``support``: ``ReferenceBackgroundEditor``, the
neutral-colour search on the policy as its fallback, BYOVLA's default tau and probe).

Per region: what the editor did (the alignment accepted or refused and why, its
correlation, the pixels copied from the reference and those left to the fallback), the
alignment error (px: the largest distance, over the frame's corners, between the warp found
and the true one: the identity, as the renderer's camera is fixed, or the camera's shift),
and the mean absolute error (grey levels, 0-255) over the region's true pixels of the edited
frame against the trial's true clean render (the same trial in the nominal condition),
beside the unedited frame's and the fallback editor's alone (the variant-free baseline).

The script is ``experiments/kitchenette_reference_check.py``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
from collections.abc import Iterable, Sequence

import jax
import numpy as np

from byovla_jax.config import ByovlaConfig
from byovla_jax.editors.align import Reference
from byovla_jax.editors.reference import ReferenceBackgroundEditor, ReferenceObjectEditor
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import reference as kref
from byovla_jax.kitchenette import render, trials
from byovla_jax.kitchenette.oracle import oracle_regions
from byovla_jax.types import Region

SPLIT = "screening"  # the check's only split: the evaluation split stays untouched
CONDITIONS = ("objects", "background", "support")
SURFACE = {"background": cat.WALL, "support": cat.COUNTER}  # a condition's changed surface
SHIFT_PX = (3.0, -2.0)  # the moved camera's (dx, dy)


@dataclasses.dataclass(frozen=True)
class Variant:
    """One reference the check gives the editors, and the warp that aligns it truly.

    Attributes:
      name: the variant's name in the rows.
      reference: the reference view (``kitchenette.reference.reference``).
      true_shift: (dx, dy) px of the true warp (frame pixel -> reference pixel).
    """

    name: str
    reference: Reference
    true_shift: tuple[float, float] = (0.0, 0.0)


def other_light(index: int = 0) -> tuple[float, ...]:
    """A lighting outside the training draws (``env._lighting``): brightness 0.75, a warm
    tint (1.1, 1.0, 0.88), the light from the other side; the scene's own texture seed."""
    own = np.asarray(kref.reference_state(index).light, np.float64)
    azimuth = -own[4] if abs(own[4]) > 0.2 else 0.8
    return (0.75, 1.1, 1.0, 0.88, float(azimuth), float(own[5]))


def variants(index: int = 0, shift_px: tuple[float, float] = SHIFT_PX) -> list[Variant]:
    """(a) ``reference(index)``, (b) it under ``other_light``, (c) it moved by ``shift_px``."""
    return [
        Variant("default", kref.reference(index)),
        Variant("other_light", kref.reference(index, light=other_light(index))),
        Variant("shifted", kref.reference(index, shift_px=shift_px), tuple(shift_px)),
    ]


def warp_error(warp, true_shift: tuple[float, float], shape) -> float:
    """The largest distance (px) over the frame's corners between ``warp`` (f32[2, 3] or
    [3, 3], frame pixel -> reference pixel) and the translation ``true_shift``."""
    h, w = shape[:2]
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1]], np.float64)
    moved = corners @ np.asarray(warp, np.float64).T
    if moved.shape[1] == 3:
        moved = moved[:, :2] / moved[:, 2:]
    true = corners[:, :2] + np.asarray(true_shift, np.float64)
    return float(np.max(np.linalg.norm(moved - true, axis=1)))


@dataclasses.dataclass(frozen=True)
class Scene:
    """One trial's frame in one condition, its clean render and the distraction's regions."""

    trial: int
    condition: str
    image: np.ndarray  # uint8[H, W, 3]
    clean: np.ndarray  # uint8[H, W, 3]: the same trial, nominal
    regions: list[Region]
    instruction: str


def scene(trial: int, condition: str, size: int = render.DEFAULT_SIZE) -> Scene:
    """Screening trial ``trial`` at reset in ``condition``, with the oracle's true regions of
    its distraction (the distractor objects, or the wall / counter)."""
    state = trials.trial_state(SPLIT, trial, 0, condition)
    image, labels = map(np.asarray, render.render_with_labels(state, size))
    clean = np.asarray(render.render(trials.trial_state(SPLIT, trial, 0, "nominal"), size))
    regions = oracle_regions(jax.device_get(state), size, label_map=labels)
    if condition == "objects":
        regions = [r for r in regions if r.kind == "object"]
    else:  # the changed surface: its region is its label's pixels (the oracle's truth)
        surface = labels == SURFACE[condition]
        regions = [r for r in regions if np.array_equal(r.mask, surface)]
    instruction = cat.TASKS[trials.trial_task(trial)].instruction
    return Scene(trial, condition, image, clean, regions, instruction)


def _error(image, clean, mask) -> float:
    """Mean absolute error (grey levels) of ``image`` against ``clean`` over ``mask``."""
    diff = np.abs(np.asarray(image, np.float64) - np.asarray(clean, np.float64))
    return float(diff[mask].mean()) if mask.any() else float("nan")


def _row(s: Scene, region: Region, variant: Variant, report: dict, edited) -> dict:
    """The JSON row of one region's edit with one variant."""
    (ref,) = report["references"]
    return {
        "trial": s.trial,
        "condition": s.condition,
        "region": region.name,
        "kind": region.kind,
        "variant": variant.name,
        "accepted": bool(ref["accepted"]),
        "alignment": ref["why"],
        "correlation": ref["correlation"],
        "alignment_error_px": round(warp_error(ref["warp"], variant.true_shift, s.image.shape), 3),
        "gain": ref["gain"],
        "pixels": report["pixels"],
        "from_reference": report["from_reference"],
        "to_fallback": report["to_fallback"],
        "fallback": report.get("fallback"),
        "outcome": report.get("outcome"),
        "why": report["why"],
        "error": round(_error(edited, s.clean, region.mask), 3),
        "unedited_error": round(_error(s.image, s.clean, region.mask), 3),
    }


def _objects(s: Scene, variant: Variant, baseline) -> list[dict]:
    """The distractor objects of ``s`` removed together by the reference object editor."""
    editor = ReferenceObjectEditor([variant.reference])
    edited, reports = editor.edit_regions(s.image, [r.mask for r in s.regions])
    mask = np.logical_or.reduce([r.mask for r in s.regions])
    alone = baseline.setdefault((s.trial, s.condition), editor.fallback(s.image, mask))
    rows = []
    for region, report in zip(s.regions, reports, strict=True):
        row = _row(s, region, variant, report, edited)
        rows.append({**row, "fallback_alone_error": round(_error(alone, s.clean, region.mask), 3)})
    return rows


def _surface(policy, s: Scene, variant: Variant, baseline, config: ByovlaConfig) -> list[dict]:
    """The wall or the counter of ``s`` restored by the reference background editor (its
    fallback: the colour search on ``policy``)."""
    (region,) = s.regions
    editor = ReferenceBackgroundEditor([variant.reference])
    key = jax.random.fold_in(jax.random.key(0), s.trial)
    kwargs = {"tau": config.tau_background, "probe": config.probe}
    edited, info = editor(key, policy, s.image, region.mask, s.instruction, **kwargs)
    if (s.trial, s.condition) not in baseline:
        search = editor.fallback(key, policy, s.image, region.mask, s.instruction, **kwargs)
        baseline[(s.trial, s.condition)] = search[0]
    alone = baseline[(s.trial, s.condition)]
    row = _row(s, region, variant, info, edited)
    return [{**row, "fallback_alone_error": round(_error(alone, s.clean, region.mask), 3)}]


def check_trials(
    policy,
    trial_indices: Iterable[int],
    variant_list: Sequence[Variant],
    conditions: Sequence[str] = CONDITIONS,
    config: ByovlaConfig | None = None,
    progress=None,
) -> list[dict]:
    """The rows (module docstring) of every screening trial, condition, variant and region.

    Args:
      policy: the policy of the backgrounds' fallback search (the shipped kitchenette one).
      trial_indices: screening trials; variant_list: ``variants()`` or others.
      conditions: distraction conditions among ``CONDITIONS``.
      config: BYOVLA's settings for tau and the probe (default ``ByovlaConfig()``).
      progress: called with a short string after each scene (None: silent).
    """
    config = config or ByovlaConfig()
    rows: list[dict] = []
    baseline: dict = {}  # (trial, condition) -> the fallback editor's frame alone
    for trial in trial_indices:
        for condition in conditions:
            s = scene(int(trial), condition)
            for variant in variant_list:
                if not s.regions:
                    continue
                if condition == "objects":
                    rows += _objects(s, variant, baseline)
                else:
                    rows += _surface(policy, s, variant, baseline, config)
            if progress is not None:
                progress(f"trial {trial} {condition}")
    return rows


def _mean(rows: list[dict], field: str) -> float | None:
    values = [r[field] for r in rows if r[field] is not None and np.isfinite(r[field])]
    return round(float(np.mean(values)), 3) if values else None


def summarize(rows: list[dict]) -> dict[str, dict[str, dict]]:
    """{variant: {condition: regions, accepted, refused (reasons and counts), share of the
    pixels from the reference, mean alignment error (accepted only), mean errors}}."""
    out: dict[str, dict[str, dict]] = {}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        out[variant] = {}
        for condition in dict.fromkeys(r["condition"] for r in rows):
            sel = [r for r in rows if r["variant"] == variant and r["condition"] == condition]
            if not sel:
                continue
            accepted = [r for r in sel if r["accepted"]]
            refused: dict[str, int] = {}
            for r in sel:
                if not r["accepted"]:  # "refused: ECC correlation 0.81 < 0.85" -> "# < #"
                    reason = re.sub(r"-?\d[\d.]*", "#", r["alignment"].removeprefix("refused: "))
                    refused[reason] = refused.get(reason, 0) + 1
            pixels = sum(r["pixels"] for r in sel)
            out[variant][condition] = {
                "regions": len(sel),
                "accepted": len(accepted),
                "refused": refused,
                "from_reference": round(sum(r["from_reference"] for r in sel) / pixels, 3),
                "with_fallback": sum(r["to_fallback"] > 0 for r in sel),
                "alignment_error_px": _mean(accepted, "alignment_error_px"),
                "error": _mean(sel, "error"),
                "unedited_error": _mean(sel, "unedited_error"),
                "fallback_alone_error": _mean(sel, "fallback_alone_error"),
            }
    return out


def format_summary(summary: dict[str, dict[str, dict]]) -> str:
    """The summary as a Markdown table (one line per variant and condition)."""
    lines = [
        "| reference | condition | regions | aligned | refused | px from reference | "
        "alignment error (px) | error | unedited | fallback alone |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for variant, by_condition in summary.items():
        for condition, s in by_condition.items():
            refused = ", ".join(f"{n} {why}" for why, n in s["refused"].items()) or "0"
            lines.append(
                f"| {variant} | {condition} | {s['regions']} | {s['accepted']} | {refused} | "
                f"{s['from_reference']:.0%} | {s['alignment_error_px']} | {s['error']} | "
                f"{s['unedited_error']} | {s['fallback_alone_error']} |"
            )
    return "\n".join(lines)


def run(
    policy,
    trial_indices: Sequence[int],
    output_dir,
    *,
    conditions: Sequence[str] = CONDITIONS,
    shift_px: tuple[float, float] = SHIFT_PX,
) -> dict:
    """The check of screening trials ``trial_indices`` with ``policy`` (the backgrounds'
    fallback search; the script's: the shipped kitchenette policy), written to
    ``output_dir/results.json`` (``load`` reads it back) and ``results.md``; returns
    {split, trials, conditions, variants, rows, summary} as saved."""
    for c in conditions:
        if c not in CONDITIONS:
            raise ValueError(f"unknown condition {c!r}; known: {', '.join(CONDITIONS)}")
    chosen = variants(shift_px=shift_px)
    rows = check_trials(policy, trial_indices, chosen, conditions, progress=print)
    results = {
        "split": SPLIT,
        "trials": [int(i) for i in trial_indices],
        "conditions": list(conditions),
        "variants": {
            v.name: {"reference": v.reference.name, "true_shift": v.true_shift} for v in chosen
        },
        "rows": rows,
        "summary": summarize(rows),
    }
    out = pathlib.Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "results.md").write_text(format_summary(results["summary"]) + "\n")
    return load(out)  # as a reader sees it (tuples as lists)


def load(output_dir) -> dict:
    """The results ``run`` wrote to ``output_dir``."""
    return json.loads((pathlib.Path(output_dir) / "results.json").read_text())
