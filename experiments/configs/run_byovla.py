r"""BYOVLA on one image (``byovla_jax.runs.single_image.run_on_image``).

    python experiments/run_byovla.py --image=frame.png --instruction="put carrot on plate" \
        --config=experiments/configs/run_byovla.py --config.byovla.tau_object=0.004 \
        --config.policy.name=octo --config.policy.path=/path/to/octo-small

``:vlm_sam3`` localizes with the VLM (``VlmClient`` from $BYOVLA_VLM_*) and SAM3:

    python experiments/run_byovla.py --image=frame.png --instruction="put carrot on plate" \
        --config=experiments/configs/run_byovla.py:vlm_sam3 \
        --config.localizer.options.segmenter_kwargs.model=/path/to/sam3
"""

import ml_collections

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.localize import sam3
from byovla_jax.runs.components import component_config, settings_config

ARGS = ("vlm_sam3",)


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    if arg and arg not in ARGS:
        raise ValueError(f"unknown run_byovla config {arg!r}; known: {', '.join(ARGS)}")
    c = ml_collections.ConfigDict()
    c.policy = component_config("analytic", box="top_left", noise_std=0.01)
    c.localizer = component_config("grid", rows=3, cols=3, kind="object")
    if arg == "vlm_sam3":
        c.localizer = component_config(
            "vlm_sam3",
            vlm_kwargs=ml_collections.ConfigDict(),  # VlmClient's: model, base_url, api_key
            segmenter_kwargs=ml_collections.ConfigDict(
                {
                    "model": sam3.DEFAULT_MODEL,  # hub id or local folder
                    "score_threshold": sam3.SCORE_THRESHOLD,
                    "redetect_every": sam3.REDETECT_EVERY,
                    "local_files_only": False,
                }
            ),
        )
    # ByovlaConfig's fields: --config.byovla.probe.num_samples=3,
    # --config.byovla.object_editor.name=opencv_ns, --config.byovla.selector.name=all, ...
    c.byovla = settings_config(ByovlaConfig())
    c.image_size = 0  # resize to image_size x image_size first (0: as read)
    c.seed = 0
    return c
