r"""BYOVLA on one image: writes the edited image, the per-region report and a heat map.

    python experiments/run_byovla.py --image=frame.png --instruction="put carrot on plate" \
        --output_dir=outputs/run_byovla \
        --config.policy.name=octo --config.policy.path=/path/to/octo-small \
        --config.localizer.name=grid --config.byovla.tau_object=0.004
    python experiments/run_byovla.py --image=frame.png --instruction="put carrot on plate" \
        --config=experiments/configs/run_byovla.py:vlm_sam3 \
        --config.localizer.options.segmenter_kwargs.model=/path/to/sam3   # VLM + SAM3

Settings: ``experiments/configs/run_byovla.py``. Outputs: <output_dir>/edited.png,
<output_dir>/report.json (one entry per region: Delta, tau, sensitive, edited, why),
<output_dir>/heatmap.png. See ``byovla_jax/runs/single_image.py``.
"""

from __future__ import annotations

import json
import pathlib

from absl import app, flags
from ml_collections import config_flags

from byovla_jax.runs import cli
from byovla_jax.runs.single_image import run_on_image

_CONFIG = config_flags.DEFINE_config_file(
    "config", str(pathlib.Path(__file__).parent / "configs" / "run_byovla.py")
)
_IMAGE = flags.DEFINE_string("image", None, "Input image file (PNG/JPEG).", required=True)
_INSTRUCTION = flags.DEFINE_string("instruction", None, "Task instruction.", required=True)
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/run_byovla", "Output folder.")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    out = run_on_image(_CONFIG.value, _IMAGE.value, _INSTRUCTION.value, _OUTPUT_DIR.value)
    print(json.dumps({k: out[k] for k in ("edited", "report", "heatmap")}, indent=2))
    for r in out["report_dict"]["regions"]:
        print(f"{r['name']:>12s} {r['kind']:10s} edited={r['edited']!s:5s} {r['why']}")


if __name__ == "__main__":
    cli.run(main)
