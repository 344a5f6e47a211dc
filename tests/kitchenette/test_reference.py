"""The reference editor on kitchenette frames: a clean view of ANOTHER scene (a training
episode, nominal, no clutter) restores objects and surfaces, aligned and lit like the frame."""

import re

import jax
import numpy as np
import pytest

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors import BACKGROUND_EDITORS, OBJECT_EDITORS
from byovla_jax.editors.align import AlignConfig, Reference, align, load_references
from byovla_jax.editors.inpaint import OpenCVInpainter, dilate
from byovla_jax.editors.reference import ReferenceFill
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import reference as kref
from byovla_jax.kitchenette import render, trials, truth
from byovla_jax.localize.base import LOCALIZERS
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.types import annotate

SIZE = 64
TRIAL = 1  # screening trial (task 1); its "nominal" condition is the true clean render


def _frame(condition):
    state = trials.trial_state("screening", TRIAL, 0, condition)
    image, labels = map(np.asarray, render.render_with_labels(state, SIZE))
    return image, labels


@pytest.fixture(scope="module")
def scenes():
    objects, labels = _frame("objects")
    wall_image, wall_labels = _frame("background")
    clean, _ = _frame("nominal")
    support_image, support_labels = _frame("support")
    distractors = (labels >= cat.NUM_BACKGROUNDS + cat.NUM_TASK_SLOTS) & (
        labels != cat.GRIPPER_LABEL
    )
    return {
        "objects": objects,
        "distractors": distractors,
        "wall_image": wall_image,
        "wall": wall_labels == cat.WALL,
        "support_image": support_image,
        "counter": support_labels == cat.COUNTER,
        "clean": clean,
    }


@pytest.fixture(scope="module")
def ref():
    return kref.reference(0)


def _error(out, clean, mask):
    return float(np.abs(np.asarray(out, float)[mask] - clean[mask]).mean())


def test_the_reference_comes_from_another_scene_with_its_occluders(ref, scenes):
    assert ref.image.shape == (SIZE, SIZE, 3) and "train 0" in ref.name
    assert 0.02 < ref.occluded.mean() < 0.2  # the task pair and the gripper only
    assert np.abs(ref.image.astype(float) - scenes["clean"]).mean() > 2  # not the oracle


def test_an_aligned_reference_restores_the_objects_far_better_than_inpainting(ref, scenes):
    image, mask, clean = scenes["objects"], scenes["distractors"], scenes["clean"]
    editor = OBJECT_EDITORS.create("reference", references=[ref])
    out, (report,) = editor.edit_regions(image, [mask])
    assert report["references"][0]["accepted"], report
    assert report["from_reference"] > 0.9 * report["pixels"]
    assert _error(out, clean, mask) < 8  # grey levels: texture seed and noise differ
    assert _error(out, clean, mask) < 0.5 * _error(OpenCVInpainter()(image, mask), clean, mask)
    assert _error(image, clean, mask) > 40
    outside = ~_grown(mask, 2)  # grown 1 px (10/640 of the width), the fallback 1 more
    np.testing.assert_array_equal(out[outside], image[outside])


def _grown(mask, px):
    return dilate(mask, px)


def test_the_wall_is_restored_from_the_reference(ref, scenes):
    out, (rest,), (report,) = ReferenceFill([ref])(scenes["wall_image"], [scenes["wall"]])
    assert not rest.any() and report["to_fallback"] == 0
    assert _error(out, scenes["clean"], scenes["wall"]) < 8
    assert _error(scenes["wall_image"], scenes["clean"], scenes["wall"]) > 100


@pytest.mark.parametrize("shift", [(3, -2), (-2, 3), (4, 0)])
def test_a_camera_shifted_by_a_few_pixels_is_aligned(scenes, shift):
    moved = kref.reference(0, shift_px=shift)
    a = align(moved, scenes["objects"], scenes["distractors"], AlignConfig())
    assert a.accepted, a.why
    np.testing.assert_allclose(a.warp[:, 2], shift, atol=0.6)  # frame pixel -> reference
    wall = scenes["wall"]
    out, (rest,), _ = ReferenceFill([moved])(scenes["wall_image"], [wall])
    assert rest.sum() < 0.25 * wall.sum()  # the strip the move brought in: the fallback's
    assert _error(out, scenes["clean"], wall & ~rest) < 10


def test_a_failed_alignment_is_refused_with_its_reason_and_falls_back(ref, scenes):
    image, mask = scenes["objects"], scenes["distractors"]
    flipped = Reference(ref.image[::-1].copy(), ref.occluded[::-1].copy(), "upside down")
    far = kref.reference(0, shift_px=(12, 0))  # beyond the allowed move
    for bad in (flipped, far):
        editor = OBJECT_EDITORS.create("reference", references=[bad])
        out, (report,) = editor.edit_regions(image, [mask])
        assert not report["references"][0]["accepted"]
        why = report["references"][0]["why"]
        assert re.match(r"refused: (ECC correlation .* < 0.85|ECC did not converge \(It)", why)
        assert report["why"].startswith("every reference refused")
        assert report["fallback"] == "opencv_telea" and report["from_reference"] == 0
        grown = _grown(mask, 1)  # the fallback gets the grown mask
        np.testing.assert_array_equal(out, OpenCVInpainter()(image, grown))
    noise = Reference(np.random.default_rng(0).integers(0, 255, image.shape, np.uint8))
    assert not align(noise, image, mask, AlignConfig()).accepted
    wrong_size = Reference(ref.image[:32, :32].copy())
    assert "differ" in align(wrong_size, image, mask, AlignConfig()).why


def test_a_lighting_change_is_matched(scenes):
    dim = kref.reference(0, light=(0.7, 1.1, 0.9, 1.0, 0.5, 3.0))
    image, wall, clean = scenes["wall_image"], scenes["wall"], scenes["clean"]
    matched, _, (report,) = ReferenceFill([dim])(image, [wall])
    raw, _, _ = ReferenceFill([dim], match_colours=False)(image, [wall])
    gain = report["references"][0]["gain"]
    # brightness x tint is a factor on linear light, the camera's gamma 1/1.1 keeps it one
    light = np.asarray(trials.trial_state("screening", TRIAL, 0, "background").light)
    want = (light[0] * light[1:4] / (0.7 * np.array([1.1, 0.9, 1.0]))) ** (1 / 1.1)
    np.testing.assert_allclose(gain, want, rtol=0.06)  # the light's direction differs too
    assert _error(matched, clean, wall) < 8
    assert _error(raw, clean, wall) > 2.5 * _error(matched, clean, wall)


def test_the_background_editor_falls_back_where_the_reference_is_occluded(ref, scenes):
    image, counter = scenes["support_image"], scenes["counter"]
    editor = BACKGROUND_EDITORS.create("reference", references=[ref])
    policy = BoxStatisticPolicy("top_left", gain=0.01)
    key, probe = jax.random.key(0), ProbeConfig(num_samples=2)
    out, info = editor(key, policy, image, counter, "put", tau=1.0, probe=probe)
    assert info["outcome"] == "fallback" and info["fallback"] == "neutral_search"
    assert 0 < info["to_fallback"] < 0.2 * info["pixels"] and info["edited"]
    assert info["fallback_info"]["outcome"] == "passed" and info["colour"] is not None
    _, (rest,), _ = editor.reference_fill(image, [counter])
    assert (out[rest] == np.asarray(info["colour"], np.uint8)).all()  # flat fill, the search's
    # between probes the same frame is edited the same way
    np.testing.assert_array_equal(editor.fill(image, counter, info["colour"]), out)


def test_references_travel_as_files_and_on_the_frame(tmp_path, ref, scenes):
    path = kref.save_reference(tmp_path / "setup.npz", ref)
    (loaded,) = load_references([path])
    np.testing.assert_array_equal(loaded.image, ref.image)
    np.testing.assert_array_equal(loaded.occluded, ref.occluded)
    assert loaded.name == ref.name
    from_file = OBJECT_EDITORS.create("reference", references=[str(path)])
    assert not from_file.needs_frame_info
    carried = OBJECT_EDITORS.create("reference")
    assert carried.needs_frame_info
    state = trials.trial_state("screening", TRIAL, 0, "objects")
    frame = truth.frame(state, SIZE)
    with pytest.raises(ValueError, match="no reference"):
        carried(frame, scenes["distractors"])
    np.testing.assert_array_equal(
        carried(annotate(frame, references=[ref]), scenes["distractors"]),
        from_file(frame, scenes["distractors"]),
    )


def test_byovla_reports_what_the_reference_did_per_object_region(ref):
    state = trials.trial_state("screening", TRIAL, 0, "objects")
    config = ByovlaConfig(selector="all", object_editor="reference")
    localizer = LOCALIZERS.create("oracle", miss_prob=0.0, dilate_px=0, erode_px=0)
    robot = Byovla(BoxStatisticPolicy("top_left"), localizer, config)
    frame = truth.frame(state, SIZE)
    _, report = robot.edit(jax.random.key(1), annotate(frame, references=[ref]), "put")
    objects = [r for r in report.regions if r.kind == "object" and r.edited]
    assert objects and all(r.extra["editor"]["editor"] == "reference" for r in objects)
    assert all(r.extra["editor"]["from_reference"] > 0 for r in objects)
