"""Perturbations inside a region's mask, used by the sensitivity probe (step 2 of Algorithm 1).

Objects are blurred, backgrounds get additive Gaussian noise; pixels outside the mask are
returned bit-for-bit unchanged, so a policy that does not look at a region sees exactly the
same input. Both perturbations share one signature,

    perturbation(key, image uint8[H, W, 3], mask bool[H, W], ...) -> uint8[H, W, 3]

and are pure and jittable; ``jax.vmap`` them over masks and keys (``in_axes=(0, None, 0)``).

Blur width is a fraction of the image width (default 25/640: the release blurs 640-pixel
camera frames with a Gaussian of standard deviation 25 px before resizing), so the same
setting means the same thing at 256x256 or 640x480. The kernel is truncated at
``BLUR_TRUNCATE`` standard deviations and renormalised; image borders are extended by
edge replication. Each separable pass is a banded matrix product (fast on every backend).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, UInt8

from byovla_jax.types import Region

DEFAULT_BLUR_SIGMA_FRAC = 25.0 / 640.0
DEFAULT_NOISE_STD = 0.075
BLUR_TRUNCATE = 3.0  # kernel radius in standard deviations


def _check(image, mask) -> None:
    # Shapes and dtypes are static under jit, so these checks also run while tracing.
    shape = tuple(image.shape)
    if len(shape) != 3 or shape[-1] != 3:
        raise ValueError(f"image must have shape [H, W, 3], got {shape}")
    if image.dtype != jnp.uint8:
        raise ValueError(f"image must be uint8 RGB, got dtype {image.dtype}")
    if tuple(mask.shape) != shape[:2]:
        raise ValueError(
            f"mask shape {tuple(mask.shape)} does not match image [H, W] = {shape[:2]}"
        )
    if mask.dtype != jnp.bool_:
        raise ValueError(f"mask must be boolean, got dtype {mask.dtype}")


def blur_radius(sigma_frac: float, width: int) -> int:
    """Static kernel radius (pixels) for a blur of ``sigma_frac * width`` standard deviation."""
    if not sigma_frac > 0:
        raise ValueError(f"blur sigma_frac must be > 0, got {sigma_frac}")
    # The small slack keeps e.g. 3 * (2 / 41) * 41 = 6.000000001 at radius 6.
    return max(1, math.ceil(BLUR_TRUNCATE * sigma_frac * width - 1e-6))


def gaussian_kernel(sigma_px: Float[Array, ""], radius: int) -> Float[Array, " L"]:
    """Normalised 1-D Gaussian taps on offsets -radius..radius (sigma may be traced)."""
    offsets = jnp.arange(-radius, radius + 1, dtype=jnp.float32)
    taps = jnp.exp(-0.5 * (offsets / sigma_px) ** 2)
    return taps / taps.sum()


def blur_matrix(sigma_px: Float[Array, ""], radius: int, size: int) -> Float[Array, "N N"]:
    """The 1-D blur along an axis of ``size`` pixels as a matrix, edges replicated.

    Row i holds the taps of output pixel i: tap o (|o| <= radius) lands on input pixel
    clip(i + o, 0, size - 1), so multiplying by it equals convolving the edge-padded signal.
    """
    taps = gaussian_kernel(sigma_px, radius)  # [L]
    offsets = jnp.arange(-radius, radius + 1)
    cols = jnp.clip(jnp.arange(size)[:, None] + offsets[None, :], 0, size - 1)  # [N, L]
    rows = jnp.broadcast_to(jnp.arange(size)[:, None], cols.shape)
    vals = jnp.broadcast_to(taps[None, :], cols.shape)
    return jnp.zeros((size, size), jnp.float32).at[rows, cols].add(vals)


def gaussian_blur(
    image: Float[Array, "H W C"], sigma_px: Float[Array, ""], radius: int
) -> Float[Array, "H W C"]:
    """Separable Gaussian blur of a float image with edge-replicated borders.

    Each 1-D pass is a banded matrix product (``blur_matrix``): on CPUs and accelerators a
    dense matmul is far faster than a one-channel convolution with a wide kernel.
    """
    h, w = image.shape[:2]
    hi = jax.lax.Precision.HIGHEST  # full f32 also where the default is TF32/bf16 (GPU, TPU)
    x = jnp.einsum("ij,jwc->iwc", blur_matrix(sigma_px, radius, h), image, precision=hi)  # along H
    return jnp.einsum("kw,iwc->ikc", blur_matrix(sigma_px, radius, w), x, precision=hi)  # along W


def to_uint8(x: Float[Array, ...]) -> UInt8[Array, ...]:
    """Rounds a float image on the [0, 255] scale to uint8."""
    return jnp.clip(jnp.round(x), 0, 255).astype(jnp.uint8)


def blur_in_mask(
    key: jax.Array,
    image: UInt8[Array, "H W 3"],
    mask: Bool[Array, "H W"],
    sigma_frac: float | Float[Array, ""] = DEFAULT_BLUR_SIGMA_FRAC,
    *,
    max_sigma_frac: float | None = None,
) -> UInt8[Array, "H W 3"]:
    """Gaussian-blurs ``image`` inside ``mask``; pixels outside the mask are unchanged.

    Args:
      key: unused (blur is deterministic); taken so every perturbation has one signature.
      image: uint8[H, W, 3].
      mask: bool[H, W].
      sigma_frac: blur standard deviation as a fraction of the image width. May be a traced
        value (the K-observations probe draws one per copy); then give ``max_sigma_frac``.
      max_sigma_frac: the largest sigma_frac that will be passed; fixes the kernel's radius
        (a static shape) when ``sigma_frac`` is traced.

    Returns:
      uint8[H, W, 3].
    """
    del key
    _check(image, mask)
    width = image.shape[1]
    if max_sigma_frac is None:
        try:
            max_sigma_frac = float(sigma_frac)
        except (TypeError, jax.errors.ConcretizationTypeError):
            raise ValueError(
                "a traced sigma_frac needs max_sigma_frac (the kernel's radius must be static)"
            ) from None
    radius = blur_radius(max_sigma_frac, width)
    sigma_px = jnp.asarray(sigma_frac, jnp.float32) * width
    blurred = to_uint8(gaussian_blur(image.astype(jnp.float32), sigma_px, radius))
    return jnp.where(mask[..., None], blurred, image)


def noise_in_mask(
    key: jax.Array,
    image: UInt8[Array, "H W 3"],
    mask: Bool[Array, "H W"],
    std: float = DEFAULT_NOISE_STD,
) -> UInt8[Array, "H W 3"]:
    """Adds N(0, std^2) noise (on the [0, 1] scale, per pixel and channel) inside ``mask``.

    The result is clipped to [0, 1] and rounded back to uint8; outside the mask the image is
    returned unchanged.
    """
    _check(image, mask)
    noise = std * jax.random.normal(key, image.shape, jnp.float32)  # [H, W, 3]
    noisy = to_uint8((image.astype(jnp.float32) / 255.0 + noise) * 255.0)
    return jnp.where(mask[..., None], noisy, image)


def fill_in_mask(
    image: UInt8[Array, "H W 3"],
    mask: Bool[Array, "H W"],
    colour: UInt8[Array, 3],
    shade: Float[Array, "H W"] | None = None,
) -> UInt8[Array, "H W 3"]:
    """Paints ``mask`` with one RGB colour (the background editor's recolouring).

    With ``shade`` (``luminance_ratio`` of the original image) each pixel gets the colour
    times its shade factor, so shadows and shading of the region survive the recolouring.
    """
    _check(image, mask)
    if shade is None:
        return jnp.where(mask[..., None], jnp.asarray(colour, jnp.uint8), image)
    shaded = to_uint8(jnp.asarray(colour, jnp.float32) * shade[..., None])
    return jnp.where(mask[..., None], shaded, image)


def neutral_colour(key: jax.Array, base_range=(0, 254), jitter: int = 30) -> UInt8[Array, 3]:
    """uint8[3]: a neutral colour as the background editor draws it (a base grey level
    uniform in ``base_range``, each channel jittered by up to +-``jitter``, clipped)."""
    k_base, k_jitter = jax.random.split(key)
    base = jax.random.randint(k_base, (1,), base_range[0], base_range[1] + 1)
    shift = jax.random.randint(k_jitter, (3,), -jitter, jitter + 1)
    return jnp.clip(base + shift, 0, 255).astype(jnp.uint8)


def recolour_in_mask(key: jax.Array, image, mask) -> UInt8[Array, "H W 3"]:
    """The edit a background would get, as a perturbation: ``mask`` painted a random
    neutral colour (``neutral_colour``), the region's shading kept (``luminance_ratio``)."""
    return fill_in_mask(image, mask, neutral_colour(key), luminance_ratio(image, mask))


LUMA = (0.299, 0.587, 0.114)  # ITU-R BT.601 luma weights
DEFAULT_SHADE_SIGMA_FRAC = 0.015  # smoothing of the shading: removes texture, keeps shadows
MAX_SHADE = 2.0


def luminance_ratio(
    image: UInt8[Array, "H W 3"],
    mask: Bool[Array, "H W"],
    sigma_frac: float = DEFAULT_SHADE_SIGMA_FRAC,
) -> Float[Array, "H W"]:
    """f32[H, W]: the region's local luminance over its median luminance (1 = typical).

    Luminance (BT.601 luma) is smoothed inside the mask only (a normalised blur, so pixels
    outside the region do not bleed into its edges) with a Gaussian of ``sigma_frac`` of
    the image width, then divided by the median luminance of the region's pixels and
    clipped to [0, ``MAX_SHADE``]. Outside the mask the ratio is 1. A shadow falling on a
    wall gives ratios below 1 there; a uniformly lit wall gives about 1 everywhere.
    """
    _check(image, mask)
    luma = image.astype(jnp.float32) @ jnp.asarray(LUMA, jnp.float32)  # [H, W]
    m = mask.astype(jnp.float32)
    radius = blur_radius(sigma_frac, image.shape[1])
    sigma_px = jnp.float32(sigma_frac * image.shape[1])
    both = gaussian_blur(jnp.stack([luma * m, m], axis=-1), sigma_px, radius)
    local = both[..., 0] / jnp.maximum(both[..., 1], 1e-6)
    median = jnp.nanmedian(jnp.where(mask, luma, jnp.nan))
    ratio = jnp.clip(local / jnp.maximum(median, 1.0), 0.0, MAX_SHADE)
    return jnp.where(mask, ratio, 1.0)


GROUP_KINDS = ("object", "background")


def group_regions(regions: Sequence[Region]) -> list[Region]:
    """One region per kind with two or more regions: the union of their masks (``group``)."""
    out = []
    for kind in GROUP_KINDS:
        members = [r for r in regions if r.kind == kind]
        if len(members) >= 2:
            union = np.logical_or.reduce([np.asarray(r.mask, bool) for r in members])
            out.append(Region(f"all {kind}s", kind, union))
    return out


def split_group_deltas(deltas, groups: Sequence[Region]) -> tuple[np.ndarray, dict[str, float]]:
    """(members' Deltas, {kind: group Delta}) of a probe whose regions were the members
    followed by ``groups`` (``group_regions`` of them)."""
    deltas = np.asarray(deltas)
    num = len(deltas) - len(groups)
    tail = deltas[num:].tolist()
    return deltas[:num], {g.kind: float(d) for g, d in zip(groups, tail, strict=True)}
