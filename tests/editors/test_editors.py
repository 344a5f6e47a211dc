import jax
import numpy as np
import pytest
from scene_utils import (
    CountingPolicy,
    box_mask,
    edit_tolerance,
    paper_and_small_frames,
    textured_image,
)

from byovla_jax.editors import BACKGROUND_EDITORS, OBJECT_EDITORS, NeutralRecolor, RecolorConfig
from byovla_jax.editors.inpaint import OpenCVInpainter, dilate, scaled_pixels
from byovla_jax.editors.recolor import AUTO_BATCH, colour_round, draw_colours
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
    editor = OBJECT_EDITORS.create(name, dilation=2, radius=3.0)  # explicit pixels
    out = editor(img, obj)
    assert out.dtype == np.uint8 and out.shape == img.shape
    np.testing.assert_allclose(out[obj], 90, atol=3)  # the red square is gone
    far = ~dilate(obj, 2)
    np.testing.assert_array_equal(out[far], img[far])  # nothing outside the dilated mask moved


def test_pixel_sizes_are_the_papers_at_640_px_scaled_to_the_width():
    editor = OpenCVInpainter()
    assert editor.pixels(640) == (3.0, 10) and editor.pixels(256) == (1.0, 4)
    assert editor.pixels(64) == (1.0, 1) and editor.pixels(1280) == (6.0, 20)
    assert scaled_pixels(10 / 640, 32) == 1  # 0.5 px rounds up; never below one pixel
    assert scaled_pixels(10 / 640, 96) == 2 and scaled_pixels(1e-4, 64) == 1
    explicit = OpenCVInpainter(radius=5.0, dilation=0)  # pixels on every frame
    assert explicit.pixels(64) == explicit.pixels(640) == (5.0, 0)
    assert (explicit.radius, explicit.dilation) == (5.0, 0)
    frac = OBJECT_EDITORS.create("opencv_ns", dilation_frac=0.05, radius_frac=0.01)
    assert frac.pixels(640) == (6.0, 32) and (frac.radius, frac.dilation) == (None, None)
    with pytest.raises(ValueError, match="not both"):
        OpenCVInpainter(dilation=3, dilation_frac=0.01)
    with pytest.raises(ValueError, match="dilation must be"):
        OpenCVInpainter(dilation=-1)
    with pytest.raises(ValueError, match="radius_frac must be in"):
        OpenCVInpainter(radius_frac=0.0)


@pytest.mark.parametrize("name", ["opencv_telea", "opencv_ns"])
def test_a_frame_and_its_downscale_lose_the_same_fraction_to_an_edit(name):
    editor = OBJECT_EDITORS.create(name)
    (big, big_mask), (small, small_mask) = paper_and_small_frames()
    fractions = []
    for image, mask in ((big, big_mask), (small, small_mask)):
        changed = np.any(editor(image, mask) != image, axis=-1)
        grown = dilate(mask, editor.pixels(image.shape[1])[1])
        assert not (changed & ~grown).any()  # the edit stays in the dilated mask
        assert changed[grown].mean() > 0.95  # and fills it (a random texture is not kept)
        fractions.append(changed.mean())
    # The same share of the frame is lost at both sizes, up to one 64-px pixel's width along
    # the grown disc's boundary (1.9% of the frame); 10 px at 64 px would lose 34%, not 8%.
    assert abs(fractions[0] - fractions[1]) <= edit_tolerance(small_mask, 1)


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
    # 3 calls of 4 candidates; the sampler is vmapped over a call's candidates, so each
    # execution sees one candidate's pair of rows (recoloured, noised).
    assert info["rounds"] == 3 and info["candidates"] == 12 and policy.batches == [2, 2, 2]
    assert "no colour of 12 tried in 3 rounds" in info["why"]
    if on_failure == "keep_best":
        assert info["outcome"] == "kept_best" and info["edited"] and info["delta"] >= 0.001
        np.testing.assert_array_equal(out[mask][0], info["colour"])
    else:
        assert info["outcome"] == "left_unedited" and not info["edited"]
        np.testing.assert_array_equal(out, img)


@pytest.mark.slow
def test_search_with_nan_actions_leaves_the_region(key):
    img = textured_image()
    policy = BoxStatisticPolicy("top_left", gain=float("nan"))
    search = NeutralRecolor(RecolorConfig(num_candidates=2, max_rounds=2))
    out, info = search(key, policy, img, box_mask(0, 10, 0, 10), INSTR, tau=0.001, probe=PROBE)
    assert info["outcome"] == "left_unedited" and "non-finite" in info["why"]
    np.testing.assert_array_equal(out, img)


@pytest.mark.slow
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


def test_auto_batch_is_sequential_on_cpu_batched_elsewhere_with_one_budget():
    cfg = RecolorConfig()
    assert cfg.num_candidates == "auto" and cfg.max_candidates == 4 * AUTO_BATCH
    assert cfg.batch_size("cpu") == 1 and cfg.batch_size("gpu") == AUTO_BATCH
    assert RecolorConfig(num_candidates=3, max_rounds=2).batch_size("gpu") == 3
    assert RecolorConfig(num_candidates=3, max_rounds=2).max_candidates == 6
    for bad in (0, -1, 2.5, True, "many"):
        with pytest.raises(ValueError, match="num_candidates"):
            RecolorConfig(num_candidates=bad)


def _all_deltas(key, policy, img, mask, total):
    s = policy.pure_sampler(INSTR, PROBE.num_samples)
    cfg = RecolorConfig(num_candidates=total, max_rounds=1)
    colours, deltas = colour_round(
        s.fn, s.params, key, np.int32(0), img, mask, None, size=total, recolor=cfg, probe=PROBE
    )
    return np.asarray(colours), np.asarray(deltas, np.float64)


@pytest.mark.slow
@pytest.mark.parametrize("outcome", ["passed", "kept_best", "left_unedited"])
def test_sequential_and_batched_searches_choose_the_same_colour_and_image(key, outcome):
    img = textured_image()
    mask = box_mask(0, 29, 0, 20)
    policy = BoxStatisticPolicy("top_left", gain=0.05, noise_std=0.01)
    total = 12
    colours, deltas = _all_deltas(key, policy, img, mask, total)
    # Candidate g's colour and Delta do not depend on the batch it is evaluated in.
    for m in (1, 5):
        for start in range(0, total, m):
            size = min(m, total - start)
            s = policy.pure_sampler(INSTR, PROBE.num_samples)
            cfg = RecolorConfig(num_candidates=m, max_rounds=1)
            c, d = colour_round(
                s.fn, s.params, key, np.int32(start), img, mask, None,
                size=size, recolor=cfg, probe=PROBE,
            )  # fmt: skip
            np.testing.assert_array_equal(np.asarray(c), colours[start : start + size])
            np.testing.assert_allclose(np.asarray(d), deltas[start : start + size], atol=1e-6)
    order = np.argsort(deltas)
    assert deltas[order[0]] + 1e-5 < deltas[order[1]]  # far apart beyond float rounding
    if outcome == "passed":  # exactly one candidate passes: the smallest Delta
        tau, want = (deltas[order[0]] + deltas[order[1]]) / 2, int(order[0])
    else:
        tau, want = 0.0, int(order[0])
    on_failure = "leave" if outcome == "left_unedited" else "keep_best"
    results = []
    for m, rounds in ((1, 12), (3, 4), (12, 1), ("auto", 2)):  # "auto" on CPU: 16 colours
        if m == "auto":
            search = NeutralRecolor(RecolorConfig(max_rounds=rounds, on_failure=on_failure))
            assert search.config.batch_size() == 1
            if outcome != "passed":
                continue  # its budget is 16 colours, not 12
        else:
            search = NeutralRecolor(RecolorConfig(m, rounds, on_failure=on_failure))
        out, info = search(key, policy, img, mask, INSTR, tau=tau, probe=PROBE)
        assert info["outcome"] == outcome
        if outcome != "left_unedited":
            assert info["colour"] == colours[want].tolist()
            np.testing.assert_allclose(info["delta"], deltas[want], atol=1e-6)
        m_int = 1 if m == "auto" else m
        if outcome == "passed":  # early exit: the batch holding the winner is the last call
            assert info["policy_calls"] == want // m_int + 1
            assert info["candidates"] == min(total, (want // m_int + 1) * m_int)
        else:
            assert info["candidates"] == total and info["policy_calls"] == total // m_int
        results.append(out)
    for out in results[1:]:
        np.testing.assert_array_equal(out, results[0])


def test_the_scale_options_travel_in_a_byovla_config_as_configs_and_the_server_give_them():
    import json

    from byovla_jax.byovla import ByovlaConfig
    from byovla_jax.settings import PartSpec

    spec = PartSpec("opencv_ns", {"dilation_frac": 0.02, "radius": 2.0})
    written = json.dumps(ByovlaConfig(object_editor=spec).to_dict())  # a config file's form
    again = ByovlaConfig.from_dict(json.loads(written))
    editor = again.object_editor.create(OBJECT_EDITORS)
    assert editor.pixels(640) == (2.0, 13) and editor.pixels(64) == (2.0, 1)  # 12.8 -> 13
    assert ByovlaConfig().object_editor.create(OBJECT_EDITORS).pixels(640) == (3.0, 10)
    with pytest.raises(ValueError, match="not both"):
        PartSpec("opencv_telea", {"dilation": 4, "dilation_frac": 0.02}).create(OBJECT_EDITORS)


@pytest.mark.parametrize("shading", ["flat", "keep"])
def test_search_batch_gives_each_region_its_own_search(shading):
    """Several regions' searches in one call per round: each result is the one-region
    search's (same colour, outcome, rounds, painted pixels; Delta to float rounding), with
    regions that pass at different rounds, one that never passes and an empty mask."""
    img = textured_image()
    policy = BoxStatisticPolicy("top_left", gain=0.05)
    search = NeutralRecolor(RecolorConfig(num_candidates=2, max_rounds=3, shading=shading))
    masks = [box_mask(0, 29, 0, 20), box_mask(0, 10, 0, 10), box_mask(5, 25, 2, 18),
             np.zeros(img.shape[:2], bool)]  # fmt: skip
    taus = [0.002, 0.0005, 1e-9, 0.001]
    keys = [jax.random.key(s) for s in range(len(masks))]
    together = search.search_batch(keys, policy, [img] * 4, masks, INSTR, taus, PROBE)
    outcomes = set()
    for k, m, tau, (out, info) in zip(keys, masks, taus, together, strict=True):
        want_out, want = search(k, policy, img, m, INSTR, tau=tau, probe=PROBE)
        assert {x: info[x] for x in ("outcome", "colour", "rounds", "candidates", "edited")} == {
            x: want[x] for x in ("outcome", "colour", "rounds", "candidates", "edited")
        }
        if want["delta"] is not None:
            assert abs(info["delta"] - want["delta"]) <= 1e-6
        np.testing.assert_array_equal(out, want_out)
        outcomes.add(info["outcome"])
    assert {"empty_mask", "kept_best"} <= outcomes and len(outcomes) >= 3


def test_searches_whose_configs_differ_only_where_the_program_does_not_read_share_a_compile():
    """A shading-keeping search with the plain probe, then with the group and recolour probe
    and another failure rule (what byovla_shade and byovla_plus differ in): the second
    search compiles nothing and chooses the same colours with the same Deltas."""
    compiles = []

    def count(event, *_, **__):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(event)

    img = textured_image()
    policy = BoxStatisticPolicy("top_left", gain=0.05)
    masks = [box_mask(0, 29, 0, 20), box_mask(0, 10, 0, 10)]
    keys, taus = [jax.random.key(s) for s in range(2)], [0.002, 0.0005]
    runs = []
    jax.monitoring.register_event_duration_secs_listener(count)
    try:
        for on_failure, probe in [
            ("keep_best", PROBE),
            ("leave", ProbeConfig(num_samples=2, group=True, background_perturbation="recolour")),
        ]:
            search = NeutralRecolor(
                RecolorConfig(num_candidates=2, max_rounds=2, shading="keep", on_failure=on_failure)
            )
            before = len(compiles)
            result = search.search_batch(keys, policy, [img] * 2, masks, INSTR, taus, probe)
            runs.append((result, len(compiles) - before))
    finally:
        jax.monitoring.unregister_event_duration_listener(count)
    (first, compiled), (second, again) = runs
    assert compiled > 0 and again == 0
    for (_, a), (_, b) in zip(first, second, strict=True):
        assert a["outcome"] == b["outcome"] == "passed"
        assert (a["colour"], a["delta"], a["rounds"]) == (b["colour"], b["delta"], b["rounds"])
