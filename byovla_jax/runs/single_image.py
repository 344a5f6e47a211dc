"""BYOVLA on one image file: the edited image, the per-region report and a Delta heat map.

    image file + instruction
      -> localizer (recorded, so the masks of the report's regions are known)
      -> Byovla.edit: probe (Delta per region), edit the sensitive irrelevant regions
      -> <output_dir>/edited.png, <output_dir>/report.json, <output_dir>/heatmap.png

Settings: ``experiments/configs/run_byovla.py``.

The heat map paints every probed region with its Delta (the largest where regions
overlap) over the frame; regions that were not probed stay blank.
"""

from __future__ import annotations

import os
from typing import Any

import cv2
import jax
import ml_collections
import numpy as np

from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.runs.components import run_spec
from byovla_jax.sweep.analysis import plot_region_heatmap, region_heatmap, save_figure
from byovla_jax.types import Region
from byovla_jax.validate import unique_region_names


class RecordingLocalizer(Localizer):
    """Passes calls through to a localizer and keeps the regions of the last frame."""

    def __init__(self, inner: Localizer):
        self.inner = inner
        self.last: list[Region] = []

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        """The inner localizer's regions of ``image`` (kept in ``last``)."""
        self.last = list(self.inner.localize(image, instruction))
        return self.last

    def reset(self) -> None:
        """Starts an episode of the inner localizer."""
        self.inner.reset()


def read_rgb(path: str, image_size: int = 0) -> np.ndarray:
    """uint8[H, W, 3] RGB from an image file; ValueError when it cannot be read."""
    if not os.path.isfile(path):
        raise ValueError(f"image file not found: {path}")
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot decode image file {path} (not an image OpenCV can read)")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if image_size:
        rgb = cv2.resize(rgb, (image_size, image_size), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(rgb)


def run_on_image(
    config: ml_collections.ConfigDict,
    image_path: str,
    instruction: str,
    output_dir: str,
    *,
    policy: Policy | None = None,
    localizer: Localizer | None = None,
) -> dict[str, Any]:
    """Runs one BYOVLA edit and writes its three outputs.

    Returns:
      {"edited": path, "report": path, "heatmap": path, "report_dict": ProbeReport dict}
    """
    if not instruction.strip():
        raise ValueError("instruction is empty")
    image = read_rgb(image_path, int(config.image_size))
    spec = run_spec(config)
    if spec.byovla is None:
        raise ValueError("the config has no byovla section: a single-image run edits the frame")
    policy = spec.create_policy().policy if policy is None else policy
    recorder = RecordingLocalizer(spec.create_localizer() if localizer is None else localizer)
    byovla = spec.create_byovla(policy, recorder)
    edited, report = byovla.edit(jax.random.key(int(config.seed)), image, instruction)

    masks = {(r.name, r.kind): r for r in unique_region_names(recorder.last)}
    shown = [
        (masks[(r.name, r.kind)], r.delta) for r in report.regions if (r.name, r.kind) in masks
    ]
    heat = region_heatmap(image.shape[:2], [m for m, _ in shown], [d for _, d in shown])

    os.makedirs(output_dir, exist_ok=True)
    paths = {
        k: os.path.join(output_dir, f"{k}.{ext}")
        for k, ext in (("edited", "png"), ("report", "json"), ("heatmap", "png"))
    }
    cv2.imwrite(paths["edited"], cv2.cvtColor(edited, cv2.COLOR_RGB2BGR))
    with open(paths["report"], "w", encoding="utf-8") as f:
        f.write(report.to_json(indent=2))
    edited_names = ", ".join(report.edited_names) or "none"
    fig = plot_region_heatmap(image, heat, f"Delta (edited: {edited_names})", edited)
    save_figure(fig, paths["heatmap"])
    return {**paths, "report_dict": report.to_dict()}
