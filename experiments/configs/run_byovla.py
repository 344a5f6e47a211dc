r"""BYOVLA on one image (``byovla_jax.runs.single_image.run_on_image``).

    python experiments/run_byovla.py --image=frame.png --instruction="put carrot on plate" \
        --config=experiments/configs/run_byovla.py --config.byovla.tau_object=0.004 \
        --config.policy.name=octo --config.policy.path=/path/to/octo-small
"""

import ml_collections

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.runs.components import component_config


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    if arg:
        raise ValueError(f"run_byovla takes no config argument, got {arg!r}")
    defaults = ByovlaConfig()
    c = ml_collections.ConfigDict()
    c.policy = component_config("analytic", box="top_left", noise_std=0.01)
    c.localizer = component_config("grid", rows=3, cols=3, kind="object")
    c.byovla = ml_collections.ConfigDict()
    c.byovla.tau_object = defaults.tau_object
    c.byovla.tau_background = defaults.tau_background
    c.byovla.selector = defaults.selector
    c.byovla.object_editor = "opencv_telea"
    c.byovla.background_editor = "neutral_search"
    c.byovla.num_samples = defaults.probe.num_samples
    c.image_size = 0  # resize to image_size x image_size first (0: as read)
    c.seed = 0
    return c
