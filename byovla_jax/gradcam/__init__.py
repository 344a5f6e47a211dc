"""GradCAM on Octo's task-image attention: the paper's baseline to the sensitivity probe.

Data flow (paper appendix "GradCAM Calculation"):

    frame uint8[H, W, 3] --(policy resize)--> Octo forward pass with fixed diffusion noise
      A[h, i, j]   attention weights of block ``layer`` between task tokens i and the
                   primary-image tokens j of the last window step              (forward)
      dA[h, i, j]  d target / d A, by ``jax.grad`` through the rest of the transformer
                   and the diffusion head, given the fixed noise               (backward)
      L[j] = 1/H sum_h mean_i(dA[h, i, j]) * mean_i(A[h, i, j])     -> [h_tok * w_tok] = 16 x 16
      upsample L to [H, W] and Gaussian-blur it                      -> score f32[H, W]
      keep pixels with score >= max - 0.25 * (max - min)             -> bool[H, W]
      intersect with the localizer's task-irrelevant regions         -> regions to edit

    maps.py      the map functions (``token_map``, ``upsample_and_blur``, ``top_quarter_mask``,
                 ``overlap_fractions``): pure and model-free
    octo.py      the Octo side: ``GradCamConfig``, ``attention_slice``, ``octo_gradcam``
    selector.py  ``select_regions`` and the "gradcam" selector

``SELECTORS`` (``byovla_jax.selectors``) resolves "gradcam" on first use, so
``Byovla(policy, ..., config=ByovlaConfig(selector="gradcam"))`` runs the baseline with
the same localizer and editors as BYOVLA: the selected regions are edited, the others
kept. The policy must be an ``OctoPolicy``; anything else fails inside the selector and
``Byovla`` then acts on the unedited frame and says why (its documented fallback).
"""

from byovla_jax.gradcam.maps import (
    UPSAMPLE_METHODS,
    GradCamMap,
    gaussian_blur,
    overlap_fractions,
    token_map,
    top_quarter_mask,
    upsample_and_blur,
)
from byovla_jax.gradcam.octo import (
    DIRECTIONS,
    AttentionSlice,
    GradCamConfig,
    attention_slice,
    freeze_stats,
    octo_gradcam,
    octo_target_fns,
)
from byovla_jax.gradcam.selector import (
    gradcam_selector,
    select_regions,
)

__all__ = [
    "DIRECTIONS",
    "UPSAMPLE_METHODS",
    "AttentionSlice",
    "GradCamConfig",
    "GradCamMap",
    "attention_slice",
    "freeze_stats",
    "gaussian_blur",
    "gradcam_selector",
    "octo_gradcam",
    "octo_target_fns",
    "overlap_fractions",
    "select_regions",
    "token_map",
    "top_quarter_mask",
    "upsample_and_blur",
]
