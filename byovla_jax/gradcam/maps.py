"""GradCAM's map, model-free: Eq. (GradCAM) on attention slices, upsampling, the top quarter.

    A[h, i, j], dA[h, i, j]  attention weights and their gradients (task x image tokens)
      -> token_map           L[j] = 1/H sum_h mean_i(dA) * mean_i(A)        f32[h_tok * w_tok]
      -> upsample_and_blur   frame-sized score                               f32[H, W]
      -> top_quarter_mask    score >= max - 0.25 * (max - min)               bool[H, W]
      -> overlap_fractions   share of each region's pixels inside the mask   f32[R]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from byovla_jax import perturb
from byovla_jax.types import Region

UPSAMPLE_METHODS = ("nearest", "linear", "cubic")


# ----------------------------------------------------------------------------- the map


def token_map(
    weights: Float[Array, "heads queries keys"],
    grads: Float[Array, "heads queries keys"],
    *,
    task_axis: int,
) -> Float[Array, " image_tokens"]:
    """Eq. (GradCAM) of the paper: L[j] = 1/H sum_h mean_i(dA[h,i,j]) * mean_i(A[h,i,j]).

    The task-token average is taken separately for the weights and for their gradients,
    then multiplied, exactly as the appendix writes it (not the mean of the products).

    Args:
      weights: attention weights of one layer restricted to task x image tokens.
      grads: d target / d weights, same shape.
      task_axis: which of the last two axes indexes task tokens: 1 when task tokens are
        the queries (rows, ``[H, task, image]``), 2 when they are the keys
        (``[H, image, task]``).

    Returns:
      f32[image_tokens], one score per image token (no ReLU, as in the paper).
    """
    if weights.shape != grads.shape or weights.ndim != 3:
        raise ValueError(
            "weights and grads must both be [heads, queries, keys]; "
            f"got {weights.shape} and {grads.shape}"
        )
    if task_axis not in (1, 2):
        raise ValueError(
            f"task_axis must be 1 (task tokens are queries) or 2 (keys), got {task_axis}"
        )
    a = jnp.mean(weights, axis=task_axis)  # [H, J]
    da = jnp.mean(grads, axis=task_axis)  # [H, J]
    return jnp.mean(da * a, axis=0)  # [J]


def gaussian_blur(x: Float[Array, "H W"], sigma: float) -> Float[Array, "H W"]:
    """Gaussian blur of a float map with ``perturb.gaussian_blur`` (edges replicated).

    ``sigma`` is in pixels and must be a Python float (it fixes the kernel size, so it is
    static under jit); ``sigma <= 0`` returns the map unchanged.
    """
    if sigma <= 0:
        return x
    radius = perturb.blur_radius(float(sigma) / x.shape[1], x.shape[1])
    return perturb.gaussian_blur(x[..., None], jnp.float32(sigma), radius)[..., 0]  # [H, W]


def upsample_and_blur(
    grid: Float[Array, "h w"],
    out_hw: tuple[int, int],
    *,
    sigma_px: float,
    method: str = "linear",
) -> Float[Array, "H W"]:
    """Resizes a token-grid map to the frame size, then Gaussian-blurs it.

    The token grid covers the whole frame (the policy resizes the full frame to its input
    size without cropping), so cell (r, c) maps to the frame block it was computed on.

    Args:
      grid: f32[h, w] scores, row-major token layout (token = row * w + col).
      out_hw: (H, W) of the frame.
      sigma_px: blur standard deviation in frame pixels (0 disables the blur).
      method: ``jax.image.resize`` method, one of ``UPSAMPLE_METHODS``.

    Returns:
      f32[H, W].
    """
    if grid.ndim != 2:
        raise ValueError(f"grid must be a 2-D [h, w] map, got shape {grid.shape}")
    if method not in UPSAMPLE_METHODS:
        raise ValueError(f"unknown upsample method {method!r}; choose one of {UPSAMPLE_METHODS}")
    h, w = (int(s) for s in out_hw)
    if h < 1 or w < 1:
        raise ValueError(f"out_hw must be positive, got {out_hw}")
    up = jax.image.resize(grid.astype(jnp.float32), (h, w), method=method)
    return gaussian_blur(up, sigma_px)


def top_quarter_mask(
    score: Float[Array, "H W"], fraction: float = 0.25
) -> Bool[Array, "H W"]:
    """Pixels whose score lies in the top ``fraction`` of the (max - min) range.

    keep = score >= max - fraction * (max - min). A flat map (max == min) carries no
    information about where the policy looks, so it selects nothing (rather than every
    pixel): the safe outcome is to leave the frame unedited. Jittable.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    lo, hi = jnp.min(score), jnp.max(score)
    cut = hi - fraction * (hi - lo)
    return (score >= cut) & (hi > lo)


def overlap_fractions(keep: np.ndarray, regions: Sequence[Region]) -> np.ndarray:
    """For each region, the fraction of its pixels inside the kept (top-quarter) mask.

    Args:
      keep: bool[H, W] top-quarter mask.
      regions: task-irrelevant regions with masks of the same [H, W].

    Returns:
      f32[R]; 0 for an empty region.
    """
    keep = np.asarray(keep, bool)
    out = np.zeros(len(regions), np.float32)
    for n, r in enumerate(regions):
        if r.mask.shape != keep.shape:
            raise ValueError(
                f"region {r.name!r}: mask shape {r.mask.shape} "
                f"does not match the map's {keep.shape}"
            )
        area = r.area
        out[n] = (np.logical_and(r.mask, keep).sum() / area) if area else 0.0
    return out


@dataclasses.dataclass(frozen=True)
class GradCamMap:
    """One frame's GradCAM result (host arrays), for selection and figures.

    Attributes:
      tokens: f32[h, w] the token-grid map L.
      score: f32[H, W] upsampled and blurred to the frame.
      keep: bool[H, W] top-quarter mask of ``score``.
      target: the scalar whose gradient was taken.
      layer: the transformer block the weights came from.
      direction: "task_to_image" or "image_to_task" (which tokens were the queries).
    """

    tokens: np.ndarray
    score: np.ndarray
    keep: np.ndarray
    target: float
    layer: int
    direction: str
