"""The oracle editor: counterfactual re-renders of the frame's own state, inside Byovla too."""

import jax
import numpy as np
import pytest

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render, truth
from byovla_jax.kitchenette.oracle import LOCALIZERS
from byovla_jax.kitchenette.oracle_edit import (
    OracleObjectEditor,
    OracleSurfaceEditor,
    counterfactual,
    oracle_editors,
)
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.types import frame_info

SIZE = 32
BLACK_WALL = protocol.TEST_WALLS[0]
OBJECTS = ["orange", "green knife", "pink plate"]


@pytest.fixture(scope="module")
def state():
    scene = env.make_scene(1, OBJECTS, wall_variant=BLACK_WALL)
    return jax.jit(env.reset)(jax.random.key(2), scene)


def _label(name):
    return cat.NUM_BACKGROUNDS + cat.OBJECT_NAMES.index(name)


def test_object_edit_removes_exactly_the_objects_pixels(state):
    frame = truth.frame(state, SIZE)
    labels = frame_info(frame)["labels"]
    orange = labels == _label("orange")
    assert orange.sum() > 3
    out = OracleObjectEditor()(frame, orange)
    want = np.asarray(render.render(counterfactual(state, _label("orange")), SIZE))
    np.testing.assert_array_equal(out[orange], want[orange])  # the scene behind the orange
    assert (np.asarray(out)[orange] != np.asarray(frame)[orange]).any(-1).mean() > 0.5
    np.testing.assert_array_equal(out[~orange], frame[~orange])  # nothing else moved
    carried = frame_info(out)
    assert not carried["state"].present[cat.OBJECT_NAMES.index("orange")]
    assert not (carried["labels"] == _label("orange")).any()
    # A mask on less than half of an object's pixels, or on the task pair, removes nothing.
    pot = labels == _label("pot")
    assert pot.any()
    np.testing.assert_array_equal(OracleObjectEditor()(frame, pot), frame)
    corner = np.zeros_like(orange)
    corner[tuple(np.argwhere(orange)[0])] = True
    np.testing.assert_array_equal(OracleObjectEditor()(frame, corner), frame)
    with pytest.raises(ValueError, match="carries none"):
        OracleObjectEditor()(np.asarray(frame), orange)


def test_surface_edit_repaints_the_wall_nominal_and_only_the_wall(state):
    objects, surfaces = oracle_editors()
    assert isinstance(surfaces, OracleSurfaceEditor) and isinstance(objects, OracleObjectEditor)
    frame = truth.frame(state, SIZE)
    labels = frame_info(frame)["labels"]
    wall = labels == cat.WALL
    out, info = surfaces(None, None, frame, wall, "x", tau=0.001)
    assert info["edited"] and info["outcome"] == "passed" and info["surface"] == "wall"
    nominal = state._replace(scene=state.scene._replace(wall_variant=protocol.NOMINAL_WALL))
    np.testing.assert_array_equal(out[wall], np.asarray(render.render(nominal, SIZE))[wall])
    np.testing.assert_array_equal(out[~wall], frame[~wall])
    assert out[wall].mean() > frame[wall].mean() + 50  # black -> white tiles
    # The counter is nominal already; the sink has no counterfactual: both unchanged.
    for label in (cat.COUNTER, cat.SINK):
        same, why = surfaces.edit(frame, labels == label)
        assert not why["edited"] and why["outcome"] == "unchanged"
        np.testing.assert_array_equal(same, frame)
    # After the object edit, the wall edit sees the objects gone (the carried state).
    knife = labels == _label("green knife")
    both = surfaces.fill(objects(frame, knife), wall)
    want = counterfactual(state, [_label("green knife"), cat.WALL])
    changed = knife | wall
    np.testing.assert_array_equal(both[changed], np.asarray(render.render(want, SIZE))[changed])
    np.testing.assert_array_equal(both[~changed], frame[~changed])


def test_byovla_hands_its_editors_the_frame_and_edits_later_frames_too(state):
    objects, surfaces = oracle_editors()
    byovla = Byovla(
        BoxStatisticPolicy("top_left", gain=1.0, noise_std=0.01),
        LOCALIZERS.create("oracle"),
        ByovlaConfig(selector="all"),
        object_editor=objects,
        background_editor=surfaces,
    )
    key = jax.random.key(0)
    nominal_scene = env.make_scene(1, (), wall_variant=protocol.NOMINAL_WALL)
    for t in range(2):  # the probe frame, then a frame that re-applies its decisions
        s = state._replace(t=state.t + t)
        edited, report = byovla.edit(jax.random.fold_in(key, t), truth.frame(s, SIZE), "x")
        assert report.fallback is None, report.notes
        want = np.asarray(render.render(s._replace(scene=nominal_scene, present=_pair(s)), SIZE))
        np.testing.assert_array_equal(edited, want)  # every distraction gone, wall nominal
        assert type(edited) is np.ndarray
        assert {r.name for r in report.regions if r.edited} == {*OBJECTS, "black painted wall"}


def _pair(s):
    present = np.zeros(cat.NUM_OBJECTS, bool)
    task = cat.TASKS[int(s.scene.task)]
    present[[task.object_slot, task.goal_slot]] = True
    return present


def test_counterfactual_of_several_labels_and_of_none():
    scene = env.make_scene(0, ["orange"], wall_variant=protocol.NOMINAL_WALL)
    s = jax.jit(env.reset)(jax.random.key(1), scene)
    assert counterfactual(s, cat.WALL) is None and counterfactual(s, cat.STOVE) is None
    assert counterfactual(s, _label("donut")) is None  # absent
    cf = counterfactual(s, [_label("orange"), cat.COUNTER])  # the counter is nominal already
    assert not bool(cf.present[cat.OBJECT_NAMES.index("orange")])
    assert int(cf.scene.counter_variant) == protocol.NOMINAL_COUNTER
    assert bool(cf.present.sum() == s.present.sum() - 1)
