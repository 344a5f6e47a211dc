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


def test_area_resizing_refuses_a_fractional_factor():
    images = jnp.zeros((1, 96, 96, 3), jnp.uint8)
    with pytest.raises(ValueError, match="integer factors: 96x96 -> 64x64"):
        resize_images(images, (64, 64), "area")
