"""GradCAM as a ``Byovla`` selector: edit the task-irrelevant regions the map points at.

``SELECTORS`` resolves "gradcam" to ``gradcam_selector`` (the paper's baseline with the
default ``GradCamConfig``) on first use; ``register_gradcam_selector`` adds variants.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from byovla_jax.gradcam.maps import GradCamMap, overlap_fractions
from byovla_jax.gradcam.octo import GradCamConfig, octo_gradcam
from byovla_jax.types import Region, RegionResult


def select_regions(
    cam: GradCamMap, regions: Sequence[Region], min_overlap: float = 0.0
) -> list[RegionResult]:
    """GradCAM's decision per region: edit it when more than ``min_overlap`` of its pixels
    lie in the top-quarter mask. Non-finite or flat maps edit nothing (safe fallback).

    ``delta`` stays None (no Eq. 1 value is computed); ``tau`` holds ``min_overlap``; the
    overlap fraction is in ``extra["gradcam_overlap"]``.
    """
    if not np.all(np.isfinite(cam.score)):
        why = "GradCAM map is not finite (non-finite gradients); not edited"
        return [RegionResult(r.name, r.kind, None, min_overlap, False, False, why) for r in regions]
    if not cam.keep.any():
        # Flat map: typically a zero gradient, e.g. every target action clipped at
        # +-max_action inside the sampler, where the clip has derivative 0.
        why = "GradCAM map is flat (zero gradient: no pixel stands out); not edited"
        return [RegionResult(r.name, r.kind, None, min_overlap, False, False, why) for r in regions]
    fractions = overlap_fractions(cam.keep, regions)
    out = []
    for r, f in zip(regions, fractions.tolist(), strict=True):
        hit = f > min_overlap
        why = (f"GradCAM top quarter covers {f:.0%} of the region "
               f"({'>' if hit else '<='} {min_overlap:.0%})")
        extra = {"gradcam_overlap": f, "gradcam_layer": cam.layer,
                 "gradcam_direction": cam.direction}
        out.append(RegionResult(r.name, r.kind, None, min_overlap, hit, False, why, extra))
    return out


def make_gradcam_selector(config: GradCamConfig | None = None):
    """A ``Byovla`` selector ``(key, policy, image, regions, instruction, byovla_config)``
    that edits the task-irrelevant regions hit by the GradCAM top-quarter mask (default
    settings: ``GradCamConfig()``)."""
    config = GradCamConfig() if config is None else config

    def gradcam_selector(key, policy, image, regions, instruction, byovla_config):
        del byovla_config  # GradCAM's settings come from ``config``
        cam = octo_gradcam(key, policy, image, instruction, config)
        return select_regions(cam, regions, config.min_overlap)

    gradcam_selector.gradcam_config = config
    return gradcam_selector


def register_gradcam_selector(name: str, config: GradCamConfig):
    """Registers a GradCAM selector with non-default settings in ``SELECTORS`` under
    ``name`` (for example another layer) and returns it; ``ByovlaConfig(selector=name)``
    then uses it."""
    from byovla_jax.byovla import SELECTORS  # the selector table sits above this module

    return SELECTORS.register(name)(make_gradcam_selector(config))


# "gradcam": the paper's baseline with the defaults (encoderblock_5 of the released
# 12-block models, the middle block in general; top quarter; any overlap).
gradcam_selector = make_gradcam_selector(GradCamConfig())
