"""The policies' image preprocessing: the paper's warm filter and resizing to a model's input.

    preprocess_images(images, size, lut, method)   uint8[B, H, W, 3] -> uint8[B, *size, 3]

``method`` is a ``jax.image.resize`` method (antialiased; Octo's is lanczos3) or "area":
block means for integer factors, OpenCV's INTER_AREA bit for bit (its rounding), which
is how the LIBERO policy's training frames were made from the 128 px renders.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# The paper's warm filter: per-channel tone curves through these points (green unchanged).
WARM_CURVE_X = (0, 64, 128, 255)
WARM_CURVE_RED = (0, 95, 175, 255)
WARM_CURVE_BLUE = (0, 55, 105, 255)


def warm_filter_lut() -> np.ndarray:
    """uint8[3, 256] lookup table (R, G, B). Four points fix one cubic (the interpolating
    cubic spline with not-a-knot ends), evaluated on 0..255, rounded and clipped."""
    x = np.arange(256, dtype=np.float64)
    lut = [
        np.polyval(np.polyfit(WARM_CURVE_X, ys, 3), x) for ys in (WARM_CURVE_RED, WARM_CURVE_BLUE)
    ]
    red, blue = (np.clip(np.round(v), 0, 255).astype(np.uint8) for v in lut)
    return np.stack([red, x.astype(np.uint8), blue])


def apply_lut(images: jax.Array, lut: jax.Array) -> jax.Array:
    """uint8[..., 3] through a per-channel uint8[3, 256] table."""
    idx = images.astype(jnp.int32)
    return jnp.stack([lut[c][idx[..., c]] for c in range(3)], axis=-1)


def _area_resize(images: jax.Array, size: tuple[int, int]) -> jax.Array:
    """f32 means of the f x g pixel blocks of uint8[B, H, W, C] (H = f * size[0],
    W = g * size[1]): OpenCV's INTER_AREA for integer factors."""
    b, h, w, c = images.shape
    fh, fw = h // size[0], w // size[1]
    if fh * size[0] != h or fw * size[1] != w:
        raise ValueError(f"area resizing needs integer factors: {h}x{w} -> {size[0]}x{size[1]}")
    x = images.astype(jnp.float32).reshape(b, size[0], fh, size[1], fw, c)
    return x.mean(axis=(2, 4))


def resize_images(images: jax.Array, size: tuple[int, int], method: str = "lanczos3") -> jax.Array:
    """uint8[B, H, W, 3] -> uint8[B, *size, 3] (antialiased, rounded, clipped), as Octo's
    ``resize_image`` (lanczos3), or ``method="area"``: block means (integer factors only,
    OpenCV's INTER_AREA, what the LIBERO policy's training frames went through). Identity
    when already that size."""
    if tuple(images.shape[1:3]) == tuple(size):
        return images
    if method == "area":
        x = _area_resize(images, size)
        # OpenCV rounds a 2x2 block's halves up (its integer fast path), others to even.
        halving = tuple(images.shape[1:3]) == (2 * size[0], 2 * size[1])
        x = jnp.floor(x + 0.5) if halving else jnp.round(x)
        return jnp.clip(x, 0, 255).astype(jnp.uint8)
    x = jax.image.resize(
        images.astype(jnp.float32),
        (images.shape[0], *size, images.shape[-1]),
        method=method,
        antialias=True,
    )
    return jnp.clip(jnp.round(x), 0, 255).astype(jnp.uint8)


def preprocess_images(
    images: jax.Array,
    size: tuple[int, int],
    lut: np.ndarray | None = None,
    method: str = "lanczos3",
) -> jax.Array:
    """Optional warm filter (``lut``), then resize to ``size``: uint8 in, uint8 out."""
    if lut is not None:
        images = apply_lut(images, jnp.asarray(lut))
    return resize_images(images, size, method)
