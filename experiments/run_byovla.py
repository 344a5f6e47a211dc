r"""BYOVLA on one image: writes the edited image, the per-region report and a heat map.

    python experiments/run_byovla.py --image frame.png --instruction "put carrot on plate" \
        --out outputs/run_byovla/ \
        --config.policy.name=octo --config.policy.path=/path/to/octo-small \
        --config.localizer.name=grid --config.byovla.tau_object=0.004

With the VLM + SAM3 localizer (a VLM server from $BYOVLA_VLM_* and a SAM3 checkpoint):

    python experiments/run_byovla.py --image frame.png --instruction "put carrot on plate" \
        --config.localizer.name=vlm_sam3 \
        --localizer_options='{"segmenter_kwargs": {"model": "/path/to/sam3"}}'

Outputs: <out>/edited.png, <out>/report.json (one entry per region: Delta, tau, sensitive,
edited, why), <out>/heatmap.png. See byovla_jax/data/single_image.py.
"""

from __future__ import annotations

import json

import ml_collections
from absl import app, flags
from ml_collections import config_flags

from byovla_jax.data.single_image import default_config, run_on_image

_IMAGE = flags.DEFINE_string("image", None, "Input image file (PNG/JPEG).", required=True)
_INSTRUCTION = flags.DEFINE_string("instruction", None, "Task instruction.", required=True)
_OUT = flags.DEFINE_string("out", "outputs/run_byovla", "Output folder.")
_CONFIG = config_flags.DEFINE_config_dict("config", default_config(), "Policy, localizer, BYOVLA.")
_LOCALIZER_OPTIONS = flags.DEFINE_string(
    "localizer_options",
    None,
    "JSON object of the localizer's constructor arguments; replaces --config.localizer.options "
    "(whose defaults are the grid's), e.g. for vlm_grounded or vlm_sam3.",
)


def main(argv):
    del argv
    config = _CONFIG.value
    if _LOCALIZER_OPTIONS.value is not None:
        options = json.loads(_LOCALIZER_OPTIONS.value)
        if not isinstance(options, dict):
            raise app.UsageError("--localizer_options must be a JSON object")
        config.localizer.options = ml_collections.ConfigDict(options)
    out = run_on_image(config, _IMAGE.value, _INSTRUCTION.value, _OUT.value)
    regions = out["report_dict"]["regions"]
    print(json.dumps({k: out[k] for k in ("edited", "report", "heatmap")}, indent=2))
    for r in regions:
        print(f"{r['name']:>12s} {r['kind']:10s} edited={r['edited']!s:5s} {r['why']}")


if __name__ == "__main__":
    app.run(main)
