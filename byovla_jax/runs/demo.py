"""The smallest end-to-end BYOVLA run: analytic policy + known regions on a synthetic frame.

The policy's x action follows the mean colour of the frame's top-left quadrant, so the
distractors touching that quadrant are the ones it is sensitive to; BYOVLA should remove
those and leave the rest. ``run`` writes original.png, edited_<step>.png and report.json
(per-frame probe reports and actions); the command line is ``experiments/demo_byovla.py``.
"""

from __future__ import annotations

import json
import pathlib

import cv2
import jax
import numpy as np

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.probe import ProbeConfig
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec
from byovla_jax.types import Region, annotate

INSTRUCTION = "put the carrot on the plate"
H, W = 120, 160


def synthetic_scene(seed: int) -> tuple[np.ndarray, list[Region]]:
    """A textured table with a dark tiled strip and three coloured distractors."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    table = np.stack([150 + 40 * np.sin(xx / 9.0), 120 + 30 * np.cos(yy / 7.0), 90 + 0 * xx], -1)
    image = np.clip(table + rng.normal(0, 25, (H, W, 3)), 0, 255).astype(np.uint8)

    def disc(cy, cx, r):
        return (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r

    tiles = np.zeros((H, W), bool)
    tiles[35:75, 10:150] = True
    image[tiles] //= 6
    objects = {
        "orange": (disc(22, 30, 12), (250, 140, 20)),  # in the watched quadrant
        "blue towel": (disc(90, 120, 16), (30, 60, 220)),
        "spoon": (disc(20, 130, 9), (200, 200, 210)),
    }
    regions = [
        Region(
            "tiles", "background", tiles & ~np.logical_or.reduce([m for m, _ in objects.values()])
        )
    ]
    for name, (mask, colour) in objects.items():
        image[mask] = np.clip(np.asarray(colour) + rng.normal(0, 20, (mask.sum(), 3)), 0, 255)
        regions.append(Region(name, "object", mask))
    return image, regions


def save_png(path: pathlib.Path, image: np.ndarray) -> None:
    """Writes an RGB uint8[H, W, 3] image as a PNG."""
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def demo_spec(selector: str, num_samples: int) -> RunSpec:
    """The demo's parts: the analytic policy watching the top-left quadrant, the regions the
    frame carries (``client_regions``) and BYOVLA with ``selector`` and K = ``num_samples``."""
    return RunSpec(
        PartSpec("analytic", {"box": "top_left", "gain": 1.0, "noise_std": 0.01}),
        PartSpec("client_regions"),
        ByovlaConfig(selector=selector, probe=ProbeConfig(num_samples=num_samples)),
    )


def run(output_dir: pathlib.Path, seed: int, selector: str, steps: int, num_samples: int) -> dict:
    """Runs ``steps`` frames of the synthetic scene through BYOVLA and writes the images and
    ``report.json`` into ``output_dir``; returns what the JSON holds."""
    output_dir.mkdir(parents=True, exist_ok=True)
    image, regions = synthetic_scene(seed)
    spec = demo_spec(selector, num_samples)
    byovla = spec.create_byovla(spec.create_policy().policy)
    frame = annotate(image, regions=regions)  # the scene's regions travel with the frame
    save_png(output_dir / "original.png", image)
    key = jax.random.key(seed)
    frames = []
    for step in range(steps):
        actions, edited, report = byovla.act(
            jax.random.fold_in(key, step), frame, INSTRUCTION, num_samples
        )
        save_png(output_dir / f"edited_{step}.png", edited)
        frames.append({"report": report.to_dict(), "actions": actions.tolist()})
        print(f"step {step}: probed={report.probed} edited={report.edited_names}")
    result = {"instruction": INSTRUCTION, "selector": selector, "seed": seed, "frames": frames}
    (output_dir / "report.json").write_text(json.dumps(result, indent=1, default=float))
    return result
