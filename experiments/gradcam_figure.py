r"""GradCAM of an Octo checkpoint on one frame: the paper's appendix figure and the maps.

Loads an Octo checkpoint (local folder or ``hf://owner/name``) as an ``OctoPolicy``, runs
one forward and one backward pass on the frame (see ``byovla_jax.gradcam``), and writes
into --output_dir:
  gradcam.png   the frame with the blurred map, the top-quarter mask, and (with
                --regions) the task-irrelevant regions GradCAM would edit;
  gradcam.npz   tokens [h, w], score [H, W], keep [H, W] (reload with ``np.load``);
  gradcam.json  instruction, layer, direction, target, seed, and per-region decisions.

    python experiments/gradcam_figure.py --checkpoint /path/to/octo-base-1.5 \
        --image frame.png --instruction "place the carrot on yellow plate" \
        --output_dir outputs/gradcam
    # regions: an .npz of boolean [H, W] masks named <kind>:<name>, e.g. "object:cup"
    python experiments/gradcam_figure.py ... --regions masks.npz --layer 5
"""

from __future__ import annotations

import json
import pathlib

import cv2
import jax
import numpy as np
from absl import app, flags

from byovla_jax import gradcam
from byovla_jax.types import Region
from byovla_jax.viz.gradcam_overlay import plot_gradcam

_CHECKPOINT = flags.DEFINE_string("checkpoint", None, "Octo checkpoint folder or hf://owner/name")
_IMAGE = flags.DEFINE_string("image", None, "RGB frame (any format OpenCV reads)")
_INSTRUCTION = flags.DEFINE_string("instruction", None, "language instruction")
_REGIONS = flags.DEFINE_string("regions", None, "optional .npz of bool masks '<kind>:<name>'")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/gradcam", "where results are written")
_LAYER = flags.DEFINE_integer("layer", None, "block index (default: the middle block, 5 of 12)")
_DATASET = flags.DEFINE_string("dataset", "bridge_dataset", "action statistics to un-normalise")
_TOKENIZER = flags.DEFINE_string("tokenizer", None, "tokenizer folder (default: the checkpoint's)")
_SEED = flags.DEFINE_integer("seed", 0, "PRNG seed of the fixed diffusion noise")


def read_image(path: pathlib.Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read an image from {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_regions(path: pathlib.Path, image_shape) -> list[Region]:
    out = []
    with np.load(path) as data:
        for key in data.files:
            kind, sep, name = key.partition(":")
            if not sep or kind not in ("object", "background"):
                raise ValueError(f"region {key!r} in {path}: name it 'object:<name>' or "
                                 "'background:<name>'")
            out.append(Region(name, kind, np.asarray(data[key], bool)))
    from byovla_jax.localize.base import check_regions

    return check_regions(out, image_shape)


def run(policy, image: np.ndarray, instruction: str, output_dir: pathlib.Path, *,
        config: gradcam.GradCamConfig | None = None,
        regions: list[Region] = (), seed: int = 0) -> dict:
    """Computes GradCAM for ``policy`` (an ``OctoPolicy``) on ``image`` and writes the files."""
    config = gradcam.GradCamConfig() if config is None else config
    output_dir.mkdir(parents=True, exist_ok=True)
    cam = gradcam.octo_gradcam(jax.random.key(seed), policy, image, instruction, config)
    results = gradcam.select_regions(cam, regions, config.min_overlap) if regions else []
    plot_gradcam(image, cam.score, cam.keep, output_dir / "gradcam.png", regions=regions,
                 selected=[r.sensitive for r in results],
                 title=f'"{instruction}" - layer {cam.layer} ({cam.direction})')
    np.savez_compressed(output_dir / "gradcam.npz", tokens=cam.tokens, score=cam.score,
                        keep=cam.keep)
    summary = {
        "instruction": instruction, "layer": cam.layer, "direction": cam.direction,
        "target": cam.target, "seed": seed, "kept_fraction": float(cam.keep.mean()),
        "regions": [{"name": r.name, "kind": r.kind, "edit": r.sensitive, "why": r.why}
                    for r in results],
    }
    (output_dir / "gradcam.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv):
    del argv
    from byovla_jax.policies.octo import OctoPolicy

    for flag in (_CHECKPOINT, _IMAGE, _INSTRUCTION):
        if flag.value is None:
            raise app.UsageError(f"--{flag.name} is required")
    policy = OctoPolicy(_CHECKPOINT.value, tokenizer=_TOKENIZER.value, dataset=_DATASET.value)
    image = read_image(pathlib.Path(_IMAGE.value))
    regions = read_regions(pathlib.Path(_REGIONS.value), image.shape) if _REGIONS.value else []
    summary = run(policy, image, _INSTRUCTION.value, pathlib.Path(_OUTPUT_DIR.value),
                  config=gradcam.GradCamConfig(layer=_LAYER.value), regions=regions,
                  seed=_SEED.value)
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    app.run(main)
