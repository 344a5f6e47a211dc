"""GradCAM of an ``OctoPolicy`` on one frame: the paper's appendix figure and the maps.

``run`` writes gradcam.png (the frame with the blurred map, the top-quarter mask and the
regions GradCAM would edit), gradcam.npz (tokens [h, w], score [H, W], keep [H, W]) and
gradcam.json (instruction, layer, direction, target, seed, per-region decisions). The
command line is ``experiments/gradcam_figure.py``.
"""

from __future__ import annotations

import json
import pathlib

import jax
import numpy as np

from byovla_jax import gradcam
from byovla_jax.types import Region
from byovla_jax.validate import check_regions
from byovla_jax.viz.gradcam_overlay import plot_gradcam


def read_regions(path: pathlib.Path, image_shape) -> list[Region]:
    """The regions of an .npz of bool[H, W] masks named ``<kind>:<name>`` (checked against
    ``image_shape``)."""
    out = []
    with np.load(path) as data:
        for key in data.files:
            kind, sep, name = key.partition(":")
            if not sep or kind not in ("object", "background"):
                raise ValueError(
                    f"region {key!r} in {path}: name it 'object:<name>' or 'background:<name>'"
                )
            out.append(Region(name, kind, np.asarray(data[key], bool)))
    return check_regions(out, image_shape)


def run(
    policy,
    image: np.ndarray,
    instruction: str,
    output_dir: pathlib.Path,
    *,
    config: gradcam.GradCamConfig | None = None,
    regions: list[Region] = (),
    seed: int = 0,
) -> dict:
    """Computes GradCAM for ``policy`` (an ``OctoPolicy``) on ``image`` uint8[H, W, 3] and
    writes the three files; returns the summary of gradcam.json."""
    config = gradcam.GradCamConfig() if config is None else config
    output_dir.mkdir(parents=True, exist_ok=True)
    cam = gradcam.octo_gradcam(jax.random.key(seed), policy, image, instruction, config)
    results = gradcam.select_regions(cam, regions, config.min_overlap) if regions else []
    plot_gradcam(
        image,
        cam.score,
        cam.keep,
        output_dir / "gradcam.png",
        regions=regions,
        selected=[r.sensitive for r in results],
        title=f'"{instruction}" - layer {cam.layer} ({cam.direction})',
    )
    np.savez_compressed(
        output_dir / "gradcam.npz", tokens=cam.tokens, score=cam.score, keep=cam.keep
    )
    summary = {
        "instruction": instruction,
        "layer": cam.layer,
        "direction": cam.direction,
        "target": cam.target,
        "seed": seed,
        "kept_fraction": float(cam.keep.mean()),
        "regions": [
            {"name": r.name, "kind": r.kind, "edit": r.sensitive, "why": r.why} for r in results
        ],
    }
    (output_dir / "gradcam.json").write_text(json.dumps(summary, indent=1))
    return summary
