"""GradCAM as a selector of Algorithm 1: edit the task-irrelevant regions the map points at.

``SELECTORS`` resolves "gradcam" to ``gradcam_selector``, a ``GradCamSelector`` with the
paper's baseline (the default ``GradCamConfig``); a config's options are ``GradCamConfig``
fields, ``ByovlaConfig(selector=PartSpec("gradcam", {"layer": 1}))``
(``GradCamSelector.with_options``). It runs one frame at a time (no ``batch_key``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from byovla_jax.gradcam.maps import GradCamMap, overlap_fractions
from byovla_jax.gradcam.octo import GradCamConfig, octo_gradcam
from byovla_jax.selection import Selector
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
        why = (
            f"GradCAM top quarter covers {f:.0%} of the region "
            f"({'>' if hit else '<='} {min_overlap:.0%})"
        )
        extra = {
            "gradcam_overlap": f,
            "gradcam_layer": cam.layer,
            "gradcam_direction": cam.direction,
        }
        out.append(RegionResult(r.name, r.kind, None, min_overlap, hit, False, why, extra))
    return out


class GradCamSelector(Selector):
    """A selector: edit the task-irrelevant regions hit by the GradCAM top-quarter mask.

    Args:
      config: GradCAM's settings (None: ``GradCamConfig()``, the paper's baseline).
    """

    def __init__(self, config: GradCamConfig | None = None):
        self.config = GradCamConfig() if config is None else config

    def __call__(self, key, policy, image, regions, instruction, config) -> list[RegionResult]:
        """GradCAM's decision per region (``select_regions``); Algorithm 1's ``config`` is
        not read (GradCAM's settings are its own)."""
        del config
        cam = octo_gradcam(key, policy, image, instruction, self.config)
        return select_regions(cam, regions, self.config.min_overlap)

    def with_options(self, **options) -> GradCamSelector:
        """The selector with ``GradCamConfig(**options)`` (TypeError on an unknown field)."""
        return GradCamSelector(GradCamConfig(**options))


gradcam_selector = GradCamSelector()
