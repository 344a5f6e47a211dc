"""The screening check of the reference editor (``kitchenette.reference_check``): the warp
error by hand, and on one screening trial each variant's alignment and fill."""

import numpy as np
import pytest

from byovla_jax.kitchenette import reference_check as rc
from byovla_jax.policies.analytic import BoxStatisticPolicy

TRIAL = 1


def test_warp_error_by_hand():
    identity = np.eye(2, 3)
    assert rc.warp_error(identity, (0, 0), (64, 64)) == 0
    assert rc.warp_error(identity, (3, -2), (64, 64)) == pytest.approx(np.sqrt(13))
    moved = np.array([[1, 0, 3], [0, 1, -2]], float)
    assert rc.warp_error(moved, (3, -2), (64, 64)) == pytest.approx(0)
    scaled = np.diag([1.1, 1.1, 1.0])  # a homography: the far corner (63, 63) moves 6.3 px
    assert rc.warp_error(scaled, (0, 0), (64, 64)) == pytest.approx(6.3 * np.sqrt(2))


@pytest.fixture(scope="module")
def variants():
    return rc.variants()


def test_the_variants_are_the_scene_under_another_light_and_moved(variants):
    default, light, shifted = variants
    assert [v.name for v in variants] == ["default", "other_light", "shifted"]
    assert shifted.true_shift == rc.SHIFT_PX and default.true_shift == (0.0, 0.0)
    brightness = light.reference.image.mean() / default.reference.image.mean()
    assert brightness < 0.9  # darker (0.75 of the brightness, through the camera's curve)
    np.testing.assert_array_equal(
        shifted.reference.image[10:50, 10:50], default.reference.image[12:52, 7:47]
    )  # moved by (3, -2): pixel (x, y) of the view is the default's (x - 3, y + 2)


@pytest.fixture(scope="module")
def rows(variants):
    policy = BoxStatisticPolicy("top_left", gain=0.05)  # the counter's fallback search
    return rc.check_trials(policy, [TRIAL], variants, ("objects", "support"))


def test_every_variant_aligns_and_restores_the_objects(rows):
    objects = [r for r in rows if r["condition"] == "objects"]
    assert {r["variant"] for r in objects} == {"default", "other_light", "shifted"}
    for r in objects:
        assert r["accepted"], r["alignment"]
        assert r["alignment_error_px"] < 1.0, r  # the shift is found, not left in
        assert r["error"] < 0.5 * r["unedited_error"], r
        assert r["from_reference"] + r["to_fallback"] >= r["pixels"] > 0
    light = [r for r in objects if r["variant"] == "other_light"]
    assert all(min(r["gain"]) > 1.05 for r in light)  # brightened to the frame's light


def test_the_counter_is_restored_and_the_summary_counts_it(rows):
    support = [r for r in rows if r["condition"] == "support"]
    assert len(support) == 3 and all("counter" in r["region"] for r in support)
    default = next(r for r in support if r["variant"] == "default")
    assert default["accepted"] and default["error"] < default["fallback_alone_error"]
    summary = rc.summarize(rows)
    assert summary["shifted"]["support"]["regions"] == 1
    n = sum(r["condition"] == "objects" and r["variant"] == "default" for r in rows)
    assert summary["default"]["objects"]["regions"] == n >= 2
    assert summary["default"]["objects"]["accepted"] == n
    table = rc.format_summary(summary)
    assert len(table.splitlines()) == 2 + 3 * 2 and "| shifted | support | 1 | 1 |" in table


def test_run_writes_results_that_load_back(tmp_path):
    policy = BoxStatisticPolicy("top_left", gain=0.05)  # unused: objects need no search
    results = rc.run(policy, [TRIAL], tmp_path, conditions=("objects",))
    assert rc.load(tmp_path) == results and results["split"] == "screening"
    assert results["variants"]["shifted"]["true_shift"] == list(rc.SHIFT_PX)
    assert (tmp_path / "results.md").read_text().startswith("| reference |")
    with pytest.raises(ValueError, match="unknown condition 'nominal'"):
        rc.run(policy, [TRIAL], tmp_path, conditions=("nominal",))
