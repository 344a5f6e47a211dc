import dataclasses

import jax
import numpy as np
import pytest
from scene_utils import CountingPolicy, scene_regions, textured_image

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors.inpaint import OpenCVInpainter, dilate
from byovla_jax.editors.recolor import RecolorConfig
from byovla_jax.localize import FixedLocalizer
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.selectors import SELECTORS
from byovla_jax.settings import PartSpec
from byovla_jax.types import Region, RegionResult

INSTR = "put the carrot on the plate"
# x follows the mean colour of the top-left quadrant. The two regions touching it are
# sensitive: the textured cup under blur, and the dark tiles under noise (clipping at 0 lifts
# their mean), while noise on a flat neutral colour mostly cancels in the mean, so the colour
# search passes quickly. (Checked over 20 keys: tiles Delta >= 1.6 tau; ~23% of colours pass.)
POLICY = BoxStatisticPolicy("top_left", gain=3.0, noise_std=0.01)
CONFIG = ByovlaConfig(
    probe=ProbeConfig(num_samples=2),
    object_editor=PartSpec("opencv_telea", {"dilation": 2}),
    background_editor=PartSpec("neutral_search", {"num_candidates": 8, "max_rounds": 3}),
)
TOUCHING = {"cup", "tiles"}


def make(policy=POLICY, regions=None, **overrides):
    cfg = dataclasses.replace(CONFIG, **overrides)
    return Byovla(
        policy, FixedLocalizer(scene_regions() if regions is None else regions), config=cfg
    )


def scene_image(seed=0):
    img = textured_image(seed)
    tiles = scene_regions()[2].mask
    img[tiles] //= 8  # dark tiles
    return img


def by_name(report):
    return {r.name: r for r in report.regions}


def test_only_sensitive_irrelevant_regions_are_edited(key):
    img = scene_image()
    edited, report = make().edit(key, img, INSTR)
    res = by_name(report)
    assert report.probed and report.step == 0
    for r in report.regions:
        assert r.sensitive == (r.delta >= r.tau) and r.edited == r.sensitive, r
    assert set(report.edited_names) == TOUCHING
    for name in ("towel", "wall", "spoon"):
        assert res[name].delta == 0.0
    # Pixels change only inside the edited regions (objects: their dilated mask).
    masks = {r.name: r.mask for r in scene_regions()}
    touched = dilate(masks["cup"], 2) | masks["tiles"]
    np.testing.assert_array_equal(edited[~touched], img[~touched])
    assert res["tiles"].extra["recolor"]["outcome"] == "passed"
    colour = res["tiles"].extra["recolor"]["colour"]
    np.testing.assert_array_equal(
        edited[masks["tiles"]], np.broadcast_to(colour, (masks["tiles"].sum(), 3))
    )
    assert '"edited": true' in report.to_json()


def test_all_selector_edits_every_region(key):
    img = scene_image()
    edited, report = make(selector="all").edit(key, img, INSTR)
    assert set(report.edited_names) == {r.name for r in scene_regions()}
    assert all(r.delta is None for r in report.regions)
    for r in scene_regions():
        assert (edited[r.mask] != img[r.mask]).any(), r.name


class ShiftingLocalizer:
    """The scene's regions, moved right by one pixel per frame (a camera that pans)."""

    def __init__(self):
        self.frame = 0

    def localize(self, image, instruction):
        regions = [
            Region(r.name, r.kind, np.roll(r.mask, self.frame, axis=1)) for r in scene_regions()
        ]
        self.frame += 1
        return regions

    def reset(self):
        self.frame = 0


@pytest.mark.slow
def test_decisions_are_cached_and_reapplied_with_each_frames_masks(key):
    counting = CountingPolicy(POLICY, host=True)
    byovla = Byovla(counting, ShiftingLocalizer(), config=CONFIG)
    img = scene_image()
    _, first = byovla.edit(jax.random.fold_in(key, 0), img, INSTR)
    calls_after_probe = len(counting.batches)
    edited, second = byovla.edit(jax.random.fold_in(key, 1), img, INSTR)
    assert first.probed and not second.probed and second.step == 1
    assert len(counting.batches) == calls_after_probe  # no policy call without a probe
    assert set(second.edited_names) == TOUCHING
    tiles_now = np.roll(scene_regions()[2].mask, 1, axis=1)
    colour = by_name(first)["tiles"].extra["recolor"]["colour"]
    np.testing.assert_array_equal(edited[tiles_now], np.broadcast_to(colour, (tiles_now.sum(), 3)))
    assert "decided at step 0" in by_name(second)["cup"].why


def test_probe_every_n_frames_and_reset(key):
    byovla = make(probe_every=2)
    img = scene_image()
    probed = [byovla.edit(jax.random.fold_in(key, i), img, INSTR)[1].probed for i in range(5)]
    assert probed == [True, False, True, False, True]
    once = make()
    assert [once.edit(key, img, INSTR)[1].probed for _ in range(3)] == [True, False, False]
    once.reset()
    assert once.step == 0 and once.edit(key, img, INSTR)[1].probed


@pytest.mark.slow
def test_background_search_failure_is_reported_and_left_unedited(key):
    # x follows the texture of the quadrant: noise on any flat colour moves it far above tau
    # (mid-grey colours only, so that clipping at 0 or 255 never swallows the noise; with
    # gain 10 a flat colour's Delta is about 8 tau).
    policy = BoxStatisticPolicy("top_left", statistic="std", gain=10.0)
    search = PartSpec(
        "neutral_search",
        {"num_candidates": 3, "max_rounds": 2, "on_failure": "leave", "base_range": (100, 150)},
    )
    img = scene_image()
    edited, report = make(policy, background_editor=search).edit(key, img, INSTR)
    tiles = by_name(report)["tiles"]
    assert tiles.sensitive and not tiles.edited
    assert (
        tiles.extra["recolor"]["outcome"] == "left_unedited"
        and tiles.extra["recolor"]["rounds"] == 2
    )
    assert any("no colour of 6 tried in 2 rounds" in n for n in report.notes)
    mask = scene_regions()[2].mask
    np.testing.assert_array_equal(edited[mask], img[mask])


def test_act_returns_actions_on_the_edited_frame(key):
    byovla = make()
    actions, edited, report = byovla.act(key, scene_image(), INSTR, num_samples=3)
    assert actions.shape == (3, 4, 7) and np.isfinite(actions).all()
    assert edited.shape == (29, 35, 3) and report.edited_names


def test_the_state_carries_the_probes_decisions_to_the_next_frames(key):
    byovla = make()
    reports = []
    for seed in range(3):
        _, report = byovla.edit(jax.random.fold_in(key, seed), scene_image(seed), INSTR)
        reports.append(report)
        assert byovla.state.report is report and byovla.step == seed + 1
    assert [r.probed for r in reports] == [True, False, False]
    assert all(set(r.edited_names) == TOUCHING for r in reports)
    state = byovla.state
    assert state.probed_at == 0 and {name for name, _ in state.decisions} == {
        r.name for r in scene_regions()
    }
    assert all(d.step == 0 for d in state.decisions.values())
    assert state.decisions[("tiles", "background")].colour is not None  # found at the probe
    byovla.reset()
    assert byovla.step == 0 and not byovla.state.decisions and byovla.state.report is None


def test_bad_input_errors_and_no_edit_reports(key):
    img = scene_image()
    byovla = make()
    with pytest.raises(ValueError, match="uint8"):
        byovla.edit(key, img.astype(np.float32), INSTR)
    with pytest.raises(ValueError, match="channels"):
        byovla.edit(key, np.zeros((29, 35, 4), np.uint8), INSTR)
    with pytest.raises(ValueError, match="shape"):
        byovla.edit(key, img[..., 0], INSTR)
    with pytest.raises(KeyError, match="did you mean 'probe'"):
        make(selector="prob")

    # Masks of another size: the localizer's error becomes a no-edit report.
    edited, report = make().edit(key, img[:20], INSTR)
    assert not report.regions and "does not match" in report.notes[0]
    np.testing.assert_array_equal(edited, img[:20])
    with pytest.raises(ValueError, match="does not match"):
        make(fallback_on_error=False).edit(key, img[:20], INSTR)

    edited, report = make(regions=[]).edit(key, img, INSTR)
    assert "no task-irrelevant regions" in report.notes[0] and not report.probed
    np.testing.assert_array_equal(edited, img)

    regions = [Region("ghost", "object", np.zeros((29, 35), bool))] + scene_regions()[:1]
    _, report = make(regions=regions).edit(key, img, INSTR)
    assert "mask is empty" in by_name(report)["ghost"].why and report.edited_names == ["cup"]


def test_nan_actions_lead_to_no_edit_with_the_reason(key):
    byovla = make(BoxStatisticPolicy("top_left", gain=float("nan")))
    img = scene_image()
    actions, edited, report = byovla.act(key, img, INSTR, num_samples=2)
    np.testing.assert_array_equal(edited, img)
    assert not report.edited_names
    assert all("non-finite" in r.why for r in report.regions)
    assert any("non-finite actions on the edited image" in n for n in report.notes)
    assert np.isnan(actions[..., 0]).all()  # gain NaN poisons x only


def test_repeated_names_get_their_own_decisions(key):
    cup = scene_regions()[0]
    far_cup = Region("cup", "object", scene_regions()[1].mask)  # a second cup, bottom right
    _, report = make(regions=[cup, far_cup]).edit(key, scene_image(), INSTR)
    res = by_name(report)
    assert set(res) == {"cup", "cup#2"} and res["cup"].edited and not res["cup#2"].edited


def test_deterministic_policy_probes_with_one_sample():
    byovla = make(BoxStatisticPolicy("top_left", noise_std=0.0))
    assert byovla.deterministic and byovla.config.probe.num_samples == 1
    assert make().config.probe.num_samples == 2


def test_selectors_registry_has_probe_and_all():
    assert {"probe", "all"} <= set(SELECTORS.names())


@pytest.mark.parametrize("bad", ["", "   ", "\n\t", None, 3, b"put the cup", ["put"]])
def test_every_entry_rejects_a_missing_instruction(key, bad):
    img = scene_image()
    byovla = make(CountingPolicy(POLICY, host=True))
    for call in (
        lambda: byovla.edit(key, img, bad),
        lambda: byovla.act(key, img, bad, 2),
    ):
        with pytest.raises(ValueError, match="instruction must be a"):
            call()
    # Rejected before any work: no probe, no policy call, no frame counted.
    assert byovla.policy.batches == [] and byovla.step == 0


@pytest.mark.slow
def test_shading_option_reaches_cached_frames(key):
    """Byovla re-applies a background decision with the editor's own fill (shading kept)."""
    shaded = dataclasses.replace(
        CONFIG, background_editor=CONFIG.background_editor.with_options(shading="keep")
    )
    byovla = Byovla(POLICY, ShiftingLocalizer(), config=shaded)
    img = scene_image()
    _, first = byovla.edit(jax.random.fold_in(key, 0), img, INSTR)
    later = img.copy()
    tiles_now = np.roll(scene_regions()[2].mask, 1, axis=1)
    rows, cols = np.nonzero(tiles_now)
    later[rows[: len(rows) // 2], cols[: len(cols) // 2]] //= 2  # a shadow on half the tiles
    edited, second = byovla.edit(jax.random.fold_in(key, 1), later, INSTR)
    assert "tiles" in second.edited_names and not second.probed
    colour = by_name(first)["tiles"].extra["recolor"]["colour"]
    painted = edited[tiles_now].astype(int)
    assert len({tuple(p) for p in painted}) > 1  # not one flat colour: shading kept
    assert np.abs(painted.mean(0) - np.asarray(colour)).max() < 0.5 * max(colour)


def _first_region_only(key, policy, image, regions, instruction, config, *, kind="object"):
    """A selector with an option: edit the first region of ``kind`` only."""
    del key, policy, image, instruction
    first = next((r.name for r in regions if r.kind == kind), None)
    return [
        RegionResult(r.name, r.kind, None, config.tau(r.kind), r.name == first, False, "first")
        for r in regions
    ]


if "first_region_only" not in SELECTORS:
    SELECTORS.register("first_region_only")(_first_region_only)


def test_the_config_names_the_parts_and_their_options(key):
    byovla = make(selector=PartSpec("first_region_only", {"kind": "background"}))
    assert isinstance(byovla.object_editor, OpenCVInpainter)
    assert (byovla.object_editor.method, byovla.object_editor.dilation) == ("telea", 2)
    assert byovla.background_editor.config == RecolorConfig(num_candidates=8, max_rounds=3)
    _, report = byovla.edit(key, scene_image(), INSTR)
    assert [r.name for r in report.regions if r.sensitive] == ["tiles"]  # the first background
    ns = make(object_editor=PartSpec("opencv_ns", {"radius": 5.0}))
    assert (ns.object_editor.method, ns.object_editor.radius) == ("ns", 5.0)


def test_ready_made_editors_replace_the_named_ones(key):
    def inpaint(image, mask):
        out = np.array(image)
        out[mask] = 0
        return out

    byovla = Byovla(POLICY, FixedLocalizer(scene_regions()), CONFIG, object_editor=inpaint)
    assert byovla.object_editor is inpaint
    edited, report = byovla.edit(key, scene_image(), INSTR)
    assert report.edited_names and (edited[scene_regions()[0].mask] == 0).all()  # the cup


@pytest.mark.parametrize(
    "make_wrapper, message",
    [
        (  # the names of the editors travel in the config now, not beside it
            lambda: Byovla(POLICY, FixedLocalizer([]), "opencv_telea"),
            "config must be a ByovlaConfig, got str",
        ),
        (
            lambda: make(selector=PartSpec("all", {"kind": "object"})),
            "selector 'all' does not take the options",
        ),
        (lambda: make(object_editor=PartSpec("opencv_telea", {"size": 3})), "size"),
    ],
)
def test_parts_that_cannot_be_built_fail_at_construction(make_wrapper, message):
    with pytest.raises((ValueError, TypeError), match=message):
        make_wrapper()
