"""The policies' image preprocessing: the paper's warm filter and resizing to a model's input.

    preprocess_images(images, size, lut, method)   uint8[B, H, W, 3] -> uint8[B, *size, 3]

``method`` is a ``jax.image.resize`` method (antialiased; Octo's is lanczos3) or "area":
OpenCV's INTER_AREA bit for bit (block means for integer factors; for others, such as
128 -> 96, each output pixel the overlap-weighted sum of the input pixels it covers, with
OpenCV's float32 weights, order of summation and rounding), which is how the LIBERO
policy's training frames were made from the 128 px renders.
"""

from __future__ import annotations

import functools
import math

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


@functools.cache
def area_weights(src: int, dst: int) -> tuple[np.ndarray, np.ndarray]:
    """INTER_AREA's weights along one axis shrinking ``src`` pixels to ``dst``: (int[dst, K]
    source indices, float32[dst, K] weights), the output pixel's cell ``[i s, (i + 1) s)``
    (s = src / dst) split over the source pixels it overlaps, in OpenCV's order, with its
    float32 weights (overlap / cell width) and its 1e-3 tolerance; unused slots weigh 0."""
    if not 0 < dst <= src:
        raise ValueError(f"area resizing shrinks: {src} -> {dst} pixels")
    scale = 1.0 / (dst / src)
    cells = []
    for i in range(dst):
        lo, hi = i * scale, i * scale + scale
        width = min(scale, src - lo)
        first, last = math.ceil(lo), min(math.floor(hi), src - 1)
        first = min(first, last)
        cell = [(first - 1, (first - lo) / width)] if first - lo > 1e-3 else []
        cell += [(j, 1.0 / width) for j in range(first, last)]
        if hi - last > 1e-3:
            cell.append((last, min(hi - last, 1.0, width) / width))
        cells.append(cell)
    k = max(len(c) for c in cells)
    index = np.zeros((dst, k), np.int32)
    weight = np.zeros((dst, k), np.float32)
    for i, cell in enumerate(cells):
        for j, (at, w) in enumerate(cell):
            index[i, j], weight[i, j] = at, np.float32(w)
    return index, weight


def _weighted_sum(x: jax.Array, axis: int, index: np.ndarray, weight: np.ndarray) -> jax.Array:
    """f32 sums along ``axis``: output i is sum_k x[index[i, k]] * weight[i, k], added in k
    order (as OpenCV does, so the float32 result is its bit for bit)."""
    shape = [1] * x.ndim
    shape[axis] = len(index)
    total = None
    for k in range(index.shape[1]):
        term = jnp.take(x, index[:, k], axis=axis) * weight[:, k].reshape(shape)
        total = term if total is None else total + term
    return total


def _fractional_area_resize(images: jax.Array, size: tuple[int, int]) -> jax.Array:
    """uint8[B, H, W, C] -> uint8[B, *size, C]: INTER_AREA for any shrinking factors (the
    rows of each input row first, then the columns of those), rounded half to even."""
    x = images.astype(jnp.float32)
    x = _weighted_sum(x, 2, *area_weights(images.shape[2], size[1]))
    x = _weighted_sum(x, 1, *area_weights(images.shape[1], size[0]))
    return jnp.clip(jnp.round(x), 0, 255).astype(jnp.uint8)


def resize_images(images: jax.Array, size: tuple[int, int], method: str = "lanczos3") -> jax.Array:
    """uint8[B, H, W, 3] -> uint8[B, *size, 3] (antialiased, rounded, clipped), as Octo's
    ``resize_image`` (lanczos3), or ``method="area"``: OpenCV's INTER_AREA (what the LIBERO
    policy's training frames went through; shrinking only). Identity when already that
    size."""
    if tuple(images.shape[1:3]) == tuple(size):
        return images
    integer = images.shape[1] % size[0] == 0 and images.shape[2] % size[1] == 0
    if method == "area" and not integer:
        return _fractional_area_resize(images, size)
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
