"""The policies' image preprocessing: "area" resizing is what the LIBERO policy trained on."""

from __future__ import annotations

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.policies.images import resize_images


@pytest.mark.parametrize("factor", [2, 4])
def test_area_resizing_equals_opencv_inter_area_bit_for_bit(factor):
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (3, 32 * factor, 32 * factor, 3), dtype=np.uint8)
    ours = np.asarray(resize_images(jnp.asarray(images), (32, 32), "area"))
    theirs = np.stack([cv2.resize(f, (32, 32), interpolation=cv2.INTER_AREA) for f in images])
    np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize("size", [(96, 96), (100, 72), (57, 128)])
def test_fractional_area_resizing_equals_opencv_inter_area_bit_for_bit(size):
    """128 px renders -> the 96 px LIBERO policy: weights, summation order and rounding."""
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 256, (4, 128, 128, 3), dtype=np.uint8)
    ramp = np.broadcast_to(np.arange(128, dtype=np.uint8)[None, :, None] * 2, (128, 128, 3))
    images = np.concatenate([noise, ramp[None], (ramp[None] // 7 * 7)])  # ties in plenty
    ours = np.asarray(resize_images(jnp.asarray(images), size, "area"))
    theirs = np.stack([cv2.resize(f, size[::-1], interpolation=cv2.INTER_AREA) for f in images])
    np.testing.assert_array_equal(ours, theirs)


def test_area_resizing_refuses_to_enlarge():
    images = jnp.zeros((1, 64, 64, 3), jnp.uint8)
    with pytest.raises(ValueError, match="area resizing shrinks: 64 -> 96 pixels"):
        resize_images(images, (96, 96), "area")
