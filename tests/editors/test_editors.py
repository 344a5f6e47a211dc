import jax
import numpy as np
import pytest
from scene_utils import CountingPolicy, box_mask, textured_image

from byovla_jax.editors import BACKGROUND_EDITORS, OBJECT_EDITORS, NeutralRecolor, RecolorConfig
from byovla_jax.editors.inpaint import OpenCVInpainter, dilate
from byovla_jax.editors.recolor import draw_colours
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig

INSTR = "wipe the table"
PROBE = ProbeConfig(num_samples=2)


def test_dilation_grows_the_mask_by_the_given_pixels():
    m = np.zeros((41, 41), bool)
    m[20, 20] = True
    grown = dilate(m, 10)
    assert grown[20, 30] and grown[30, 20] and not grown[20, 31] and not grown[31, 20]
    assert not grown[28, 28]  # a disc, not a square (diagonal distance 11.3 > 10)


@pytest.mark.parametrize("name", ["opencv_telea", "opencv_ns"])
def test_inpainting_removes_an_object_from_a_flat_scene(name):
    img = np.full((31, 37, 3), 90, np.uint8)
    obj = box_mask(10, 18, 12, 22, (31, 37))
    img[obj] = (220, 30, 30)
    editor = OBJECT_EDITORS.create(name, dilation=2)
    out = editor(img, obj)
    assert out.dtype == np.uint8 and out.shape == img.shape
    np.testing.assert_allclose(out[obj], 90, atol=3)  # the red square is gone
    far = ~dilate(obj, 2)
    np.testing.assert_array_equal(out[far], img[far])  # nothing outside the dilated mask moved


def test_inpainter_input_checks_and_empty_mask():
    editor = OpenCVInpainter()
    img = textured_image()
    np.testing.assert_array_equal(editor(img, np.zeros(img.shape[:2], bool)), img)
    with pytest.raises(ValueError, match="boolean"):
        editor(img, np.zeros(img.shape[:2], np.uint8))
    with pytest.raises(ValueError, match="does not match"):
        editor(img, np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="method"):
        OpenCVInpainter("lama")


def test_neutral_colours_follow_the_recipe(key):
    cfg = RecolorConfig(base_range=(100, 140), jitter=30)
    c = np.asarray(draw_colours(key, 500, cfg)).astype(int)
    assert c.shape == (500, 3) and c.min() >= 70 and c.max() <= 170
    assert (c.max(1) - c.min(1)).max() <= 60  # channels within +-30 of one base
    assert len({tuple(x) for x in c}) > 100


@pytest.mark.slow
def test_search_takes_the_first_passing_colour_in_one_batched_call_per_round(key):
    img = textured_image()
    mask = box_mask(0, 29, 0, 20)
    # x follows the mean of the top-left quadrant: noise on a flat grey barely moves it.
    policy = CountingPolicy(BoxStatisticPolicy("top_left", gain=0.01), host=True)
    search = NeutralRecolor(RecolorConfig(num_candidates=6, max_rounds=3))
    out, info = search(key, policy, img, mask, INSTR, tau=0.001, probe=PROBE)
    assert info["outcome"] == "passed" and info["edited"] and info["rounds"] == 1
    assert policy.batches == [12]  # 2M rows, one call
    assert info["delta"] < 0.001
    np.testing.assert_array_equal(out[mask], np.broadcast_to(info["colour"], out[mask].shape))
    np.testing.assert_array_equal(out[~mask], img[~mask])


@pytest.mark.slow
@pytest.mark.parametrize("on_failure", ["keep_best", "leave"])
def test_search_stops_after_max_rounds_and_says_so(key, on_failure):
    img = textured_image()
    mask = box_mask(0, 29, 0, 20)
    # x follows the texture (std) of the quadrant: noise on any flat colour moves it by
    # about gain * 0.075 >> tau, so no colour can pass.
    policy = CountingPolicy(BoxStatisticPolicy("top_left", statistic="std", gain=1.0), host=False)
    search = BACKGROUND_EDITORS.create(
        "neutral_search", num_candidates=4, max_rounds=3, on_failure=on_failure
    )
    out, info = search(key, policy, img, mask, INSTR, tau=0.001, probe=PROBE)
    jax.effects_barrier()
    assert info["rounds"] == 3 and info["candidates"] == 12 and policy.batches == [8, 8, 8]
    assert "no colour of 12 tried in 3 rounds" in info["why"]
    if on_failure == "keep_best":
        assert info["outcome"] == "kept_best" and info["edited"] and info["delta"] >= 0.001
        np.testing.assert_array_equal(out[mask][0], info["colour"])
    else:
        assert info["outcome"] == "left_unedited" and not info["edited"]
        np.testing.assert_array_equal(out, img)


def test_search_with_nan_actions_leaves_the_region(key):
    img = textured_image()
    policy = BoxStatisticPolicy("top_left", gain=float("nan"))
    search = NeutralRecolor(RecolorConfig(num_candidates=2, max_rounds=2))
    out, info = search(key, policy, img, box_mask(0, 10, 0, 10), INSTR, tau=0.001, probe=PROBE)
    assert info["outcome"] == "left_unedited" and "non-finite" in info["why"]
    np.testing.assert_array_equal(out, img)


def test_shading_search_keeps_the_regions_shadows_and_reapplies_them_per_frame(key):
    img = np.full((40, 40, 3), 240, np.uint8)
    wall = box_mask(0, 23, 0, 39, (40, 40))
    img[wall] = 160
    img[4:16, 8:20] = 80  # a shadow on the wall, half its luminance
    policy = BoxStatisticPolicy("top_left", gain=0.01)
    flat = NeutralRecolor(RecolorConfig(num_candidates=4, max_rounds=2))
    keep = BACKGROUND_EDITORS.create(
        "neutral_search", num_candidates=4, max_rounds=2, shading="keep"
    )
    out_flat, info_flat = flat(key, policy, img, wall, INSTR, tau=0.01, probe=PROBE)
    out, info = keep(key, policy, img, wall, INSTR, tau=0.01, probe=PROBE)
    assert info["edited"] and info_flat["colour"] == info["colour"]  # same draws, other fill
    colour = np.asarray(info["colour"], float)
    np.testing.assert_array_equal(out[~wall], img[~wall])
    np.testing.assert_allclose(out[10, 14], colour * 0.5, atol=3)  # the shadow survives
    np.testing.assert_allclose(out[20, 30], colour, atol=3)
    assert len({tuple(p) for p in out_flat[wall]}) == 1  # flat: one colour, shadow gone
    # A later frame: the shadow moved; the cached colour is painted with that frame's shading.
    later = np.full_like(img, 240)
    later[wall] = 160
    later[4:16, 24:36] = 80
    again = keep.fill(later, wall, info["colour"])
    np.testing.assert_allclose(again[10, 30], colour * 0.5, atol=3)
    np.testing.assert_allclose(again[10, 14], colour, atol=3)
    with pytest.raises(ValueError, match="shading"):
        RecolorConfig(shading="soft")
