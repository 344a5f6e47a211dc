import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scene_utils import box_mask, textured_image

from byovla_jax import perturb


def test_blur_changes_only_inside_the_mask(key):
    img = textured_image()
    mask = box_mask(4, 15, 6, 20)
    out = np.asarray(perturb.blur_in_mask(key, img, mask))
    assert out.dtype == np.uint8 and out.shape == img.shape
    np.testing.assert_array_equal(out[~mask], img[~mask])
    assert (out[mask] != img[mask]).mean() > 0.9


def test_blur_of_an_impulse_is_the_gaussian_kernel(key):
    # A single bright pixel on black, far from the borders: the blurred values are
    # 255 * k[i] * k[j] with k the normalised taps of the documented sigma and radius.
    img = np.zeros((41, 41, 3), np.uint8)
    img[20, 20] = 255
    frac = 2.0 / 41  # sigma = 2 px, radius = ceil(3 * 2) = 6
    out = np.asarray(perturb.blur_in_mask(key, img, np.ones((41, 41), bool), frac)).astype(float)
    offsets = np.arange(-6, 7)
    taps = np.exp(-0.5 * (offsets / 2.0) ** 2)
    taps /= taps.sum()
    expected = np.round(255 * np.outer(taps, taps))
    np.testing.assert_allclose(out[14:27, 14:27, 0], expected, atol=1)
    assert out[20 + 7, 20].sum() == 0  # beyond the radius nothing arrives
    assert perturb.blur_radius(frac, 41) == 6


def test_blur_keeps_a_flat_image_flat_including_borders(key):
    img = np.full((9, 13, 3), 77, np.uint8)
    out = np.asarray(perturb.blur_in_mask(key, img, np.ones((9, 13), bool), 0.5))  # radius > image
    np.testing.assert_array_equal(out, img)


def test_noise_statistics_and_clipping(key):
    grey = np.full((64, 64, 3), 128, np.uint8)
    mask = box_mask(0, 64, 0, 32, (64, 64))
    out = np.asarray(perturb.noise_in_mask(key, grey, mask, 0.075)).astype(float)
    np.testing.assert_array_equal(out[~mask], 128)
    inside = out[mask] / 255.0
    assert abs(inside.std() - 0.075) < 0.005 and abs(inside.mean() - 128 / 255) < 0.005
    white = np.full((64, 64, 3), 255, np.uint8)
    out_w = np.asarray(perturb.noise_in_mask(key, white, mask))
    assert out_w.max() == 255 and out_w[mask].mean() < 250  # clipped from above only


def test_noise_depends_on_the_key_only(key):
    img = textured_image()
    mask = box_mask(3, 20, 3, 30)
    a = perturb.noise_in_mask(key, img, mask)
    np.testing.assert_array_equal(a, perturb.noise_in_mask(key, img, mask))
    assert (np.asarray(a) != np.asarray(perturb.noise_in_mask(jax.random.key(1), img, mask))).any()


def test_vmap_over_masks_and_keys_with_traced_sigma(key):
    img = textured_image()
    masks = np.stack([box_mask(0, 10, 0, 10), box_mask(10, 29, 5, 35), box_mask(0, 0, 0, 0)])
    keys = jax.random.split(key, 3)
    sig = jnp.array([0.02, 0.05, 0.03])
    blur = jax.jit(
        jax.vmap(lambda k, m, s: perturb.blur_in_mask(k, img, m, s, max_sigma_frac=0.05))
    )
    noise = jax.jit(jax.vmap(perturb.noise_in_mask, in_axes=(0, None, 0)))
    for out in (blur(keys, masks, sig), noise(keys, img, masks)):
        out = np.asarray(out)
        assert out.shape == (3, *img.shape)
        for m, o in zip(masks, out, strict=True):
            np.testing.assert_array_equal(o[~m], img[~m])
    # The traced blur equals the one with a static sigma (the padding radius does not matter).
    np.testing.assert_array_equal(
        np.asarray(blur(keys, masks, sig))[0],
        np.asarray(perturb.blur_in_mask(key, img, masks[0], 0.02)),
    )


def test_bad_inputs_raise_clear_errors(key):
    img = textured_image()
    with pytest.raises(ValueError, match="uint8"):
        perturb.blur_in_mask(key, img.astype(np.float32), box_mask(0, 2, 0, 2))
    with pytest.raises(ValueError, match="does not match"):
        perturb.noise_in_mask(key, img, np.zeros((5, 5), bool))
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        perturb.noise_in_mask(key, img[..., :2], box_mask(0, 2, 0, 2))
    with pytest.raises(ValueError, match="boolean"):
        perturb.noise_in_mask(key, img, box_mask(0, 2, 0, 2).astype(np.uint8))
    with pytest.raises(ValueError, match="max_sigma_frac"):
        jax.jit(lambda s: perturb.blur_in_mask(key, img, box_mask(0, 2, 0, 2), s))(0.1)


def _shadowed_wall():
    """A 40x40 frame: a grey wall (rows 0-23) with a shadow square, a white counter below."""
    img = np.full((40, 40, 3), 240, np.uint8)
    wall = np.zeros((40, 40), bool)
    wall[:24] = True
    img[wall] = 160
    shadow = np.zeros_like(wall)
    shadow[4:16, 8:20] = True
    img[shadow] = 80  # half the wall's luminance
    return img, wall, shadow


def test_luminance_ratio_keeps_shadows_and_ignores_pixels_outside_the_region():
    img, wall, shadow = _shadowed_wall()
    ratio = np.asarray(perturb.luminance_ratio(jnp.asarray(img), jnp.asarray(wall)))
    np.testing.assert_allclose(ratio[7:13, 11:17], 0.5, atol=0.02)  # inside the shadow
    np.testing.assert_allclose(ratio[18:24, 26:], 1.0, atol=0.02)  # lit wall, by the counter
    np.testing.assert_array_equal(ratio[~wall], 1.0)
    # The white counter does not brighten the wall's lower edge (normalised masked blur).
    assert abs(ratio[23, 30] - 1.0) < 0.02
    colour = np.array([100, 120, 140], np.uint8)
    out = np.asarray(perturb.fill_in_mask(jnp.asarray(img), jnp.asarray(wall), colour, ratio))
    np.testing.assert_array_equal(out[~wall], img[~wall])
    np.testing.assert_allclose(out[10, 14], colour * 0.5, atol=3)
    np.testing.assert_allclose(out[20, 34], colour, atol=3)
