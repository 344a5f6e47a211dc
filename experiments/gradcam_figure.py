r"""GradCAM of an Octo checkpoint on one frame: the paper's appendix figure and the maps.

Loads an Octo checkpoint (local folder or ``hf://owner/name``) through the policy factory
(a ``RunSpec`` of the raw "octo" policy), runs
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

from absl import app, flags

from byovla_jax import gradcam
from byovla_jax.runs import cli
from byovla_jax.runs.gradcam_figure import read_regions, run
from byovla_jax.runs.single_image import read_rgb
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec

_CHECKPOINT = flags.DEFINE_string("checkpoint", None, "Octo checkpoint folder or hf://owner/name")
_IMAGE = flags.DEFINE_string("image", None, "RGB frame (any format OpenCV reads)")
_INSTRUCTION = flags.DEFINE_string("instruction", None, "language instruction")
_REGIONS = flags.DEFINE_string("regions", None, "optional .npz of bool masks '<kind>:<name>'")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/gradcam", "where results are written")
_LAYER = flags.DEFINE_integer("layer", None, "block index (default: the middle block, 5 of 12)")
_DATASET = flags.DEFINE_string("dataset", "bridge_dataset", "action statistics to un-normalise")
_TOKENIZER = flags.DEFINE_string("tokenizer", None, "tokenizer folder (default: the checkpoint's)")
_SEED = flags.DEFINE_integer("seed", 0, "PRNG seed of the fixed diffusion noise")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    for flag in (_CHECKPOINT, _IMAGE, _INSTRUCTION):
        if flag.value is None:
            raise app.UsageError(f"--{flag.name} is required")
    octo = {"path": _CHECKPOINT.value, "tokenizer": _TOKENIZER.value, "dataset": _DATASET.value}
    policy = RunSpec(PartSpec("octo", octo), byovla=None).create_policy().policy
    image = read_rgb(_IMAGE.value)
    regions = read_regions(pathlib.Path(_REGIONS.value), image.shape) if _REGIONS.value else []
    summary = run(
        policy,
        image,
        _INSTRUCTION.value,
        pathlib.Path(_OUTPUT_DIR.value),
        config=gradcam.GradCamConfig(layer=_LAYER.value),
        regions=regions,
        seed=_SEED.value,
    )
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    cli.run(main)
