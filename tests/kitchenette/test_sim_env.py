"""Dynamics, grasping and success of the kitchenette on scripted trajectories."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, expert, protocol

OPEN, CLOSE = 1.0, 0.0
step = jax.jit(env.step)
rollout = jax.jit(env.rollout)
reset = jax.jit(env.reset)
reset_batch = jax.jit(jax.vmap(env.reset))
expert_batch = jax.jit(jax.vmap(lambda k, s: expert.expert_rollout(k, s, 60, 0.002)))


def act(dx=0.0, dy=0.0, dz=0.0, grip=OPEN):
    return jnp.array([dx, dy, dz, 0, 0, 0, grip], jnp.float32)


def move_to(state, target, grip):
    """Scripted straight-line moves of <= 1 cm per axis until the gripper is at target."""
    for _ in range(60):
        d = np.clip(np.asarray(target) - np.asarray(state.gripper), -0.01, 0.01)
        if np.abs(d).max() < 1e-6:
            break
        state = step(state, act(*d, grip=grip))
    return state


def pick_and_place(state, place_xy):
    """A hand-written pick and place of the task object to place_xy."""
    o = int(env.object_slot_of(state))
    obj = np.asarray(state.obj_pos[o])
    state = move_to(state, [obj[0], obj[1], 0.08], OPEN)
    state = move_to(state, [obj[0], obj[1], 0.01], OPEN)
    state = step(state, act(grip=CLOSE))
    assert int(state.held) == o
    state = move_to(state, [obj[0], obj[1], 0.10], CLOSE)
    state = move_to(state, [place_xy[0], place_xy[1], 0.10], CLOSE)
    state = move_to(state, [place_xy[0], place_xy[1], 0.06], CLOSE)
    return step(state, act(grip=OPEN))


@pytest.mark.parametrize("task", [0, 1])
def test_scripted_pick_and_place_on_goal_succeeds(task):
    state = reset(jax.random.key(3), env.make_scene(task))
    goal = np.asarray(state.obj_pos[int(env.goal_slot_of(state))])
    assert not bool(env.success(state))
    final = pick_and_place(state, goal[:2])
    assert int(final.held) == -1
    assert bool(env.success(final))
    o = cat.TASKS[task].object_slot
    # Released on the plate's top / the pot's floor, not the counter.
    assert float(final.obj_pos[o, 2]) > 0.0


def test_release_off_goal_fails_and_rests_on_counter():
    state = reset(jax.random.key(4), env.make_scene(0))
    final = pick_and_place(state, (-0.15, 0.25))
    assert not bool(env.success(final))
    assert float(final.obj_pos[0, 2]) == 0.0
    np.testing.assert_allclose(np.asarray(final.obj_pos[0, :2]), (-0.15, 0.25), atol=0.03)


def test_no_op_and_holding_fail():
    state = reset(jax.random.key(5), env.make_scene(1))
    noop = rollout(state, jnp.tile(act(), (60, 1)))
    assert not bool(env.success(noop))
    np.testing.assert_allclose(noop.obj_pos, state.obj_pos)
    # Carried over the pot but never released: not a success.
    goal = np.asarray(state.obj_pos[3])
    s = pick_and_place(state, goal[:2])
    s = step(s, act(dz=0.01, grip=CLOSE))  # re-close: nothing to grasp while rising
    assert int(s.held) == -1  # it was released in pick_and_place
    held = reset(jax.random.key(5), env.make_scene(1))
    obj = np.asarray(held.obj_pos[1])
    held = move_to(held, [obj[0], obj[1], 0.01], OPEN)
    held = step(held, act(grip=CLOSE))
    held = move_to(held, [goal[0], goal[1], 0.06], CLOSE)
    assert int(held.held) == 1 and not bool(env.success(held))


def test_gripper_threshold_clipping_and_workspace():
    state = reset(jax.random.key(0), env.make_scene(0))
    assert not bool(step(state, act(grip=0.69)).gripper_open)
    assert bool(step(state, act(grip=0.7)).gripper_open)
    s = step(state, act(dx=0.5, dy=-0.5, dz=0.5))
    np.testing.assert_allclose(
        np.asarray(s.gripper - state.gripper),
        [env.MAX_STEP, -env.MAX_STEP, env.MAX_STEP],
        atol=1e-6,
    )
    s = step(state, jnp.array([jnp.nan, 0, 0, 0, 0, 0, 1.0]))
    np.testing.assert_allclose(s.gripper, state.gripper)
    far = rollout(state, jnp.tile(act(dz=-0.02), (30, 1)))
    assert float(far.gripper[2]) == pytest.approx(env.WORKSPACE_LO[2])


def test_closing_away_from_objects_grasps_nothing():
    state = reset(jax.random.key(1), env.make_scene(0))
    s = move_to(state, [0.2, 0.3, 0.01], OPEN)
    s = step(s, act(grip=CLOSE))
    assert int(s.held) == -1
    # Closing high above the carrot grasps nothing either.
    obj = np.asarray(state.obj_pos[0])
    s = move_to(state, [obj[0], obj[1], 0.09], OPEN)
    assert int(step(s, act(grip=CLOSE)).held) == -1


@pytest.mark.slow
def test_task_object_jitter_is_1_to_3_cm():
    keys = jax.random.split(jax.random.key(0), 200)
    states = reset_batch(keys, jax.tree.map(lambda x: jnp.stack([x] * 200), env.make_scene(0)))
    r = np.linalg.norm(np.asarray(states.obj_pos[:, 0, :2]) - env.NOMINAL_OBJECT_XY[0], axis=-1)
    assert r.min() >= 0.01 - 1e-6 and r.max() <= 0.03 + 1e-6
    assert r.max() - r.min() > 0.015  # actually varies


@pytest.mark.slow
@pytest.mark.parametrize("task", [0, 1])
def test_objects_condition_places_its_distractors_off_the_path(task):
    keys = jax.random.split(jax.random.key(task), 64)
    scenes = jax.jit(jax.vmap(lambda k: protocol.sample_scene(k, task, "objects")))(keys)
    states = reset_batch(keys, scenes)
    placed = np.asarray(states.present).sum(1) - 2
    np.testing.assert_array_equal(placed, np.asarray(scenes.distractors).sum(1))
    lo, hi = protocol.TEST_OBJECT_COUNT
    assert placed.min() >= lo and placed.max() <= hi
    radius = cat.kind_table()["radius"]
    o, g = cat.TASKS[task].object_slot, cat.TASKS[task].goal_slot
    for b in range(len(keys)):
        pos = np.asarray(states.obj_pos[b, :, :2])
        for slot in np.flatnonzero(np.asarray(states.present[b])):
            if slot in (o, g):
                continue
            d = min(
                _seg_dist(pos[slot], env.GRIPPER_START[:2], pos[o]),
                _seg_dist(pos[slot], pos[o], pos[g]),
            )
            assert d > radius[slot] + protocol.TEST_PATH_MARGIN - 1e-6


@pytest.mark.parametrize("task", [0, 1])
@pytest.mark.parametrize("condition", protocol.CONDITIONS)
def test_expert_succeeds_batched(task, condition):
    keys = jax.random.split(jax.random.key(7), 16)
    scenes = jax.jit(jax.vmap(lambda k: protocol.sample_scene(k, task, condition)))(keys)
    states = reset_batch(keys, scenes)
    final, _, actions = expert_batch(keys, states)
    assert np.asarray(jax.vmap(env.success)(final)).all()
    assert np.abs(np.asarray(actions[..., :3])).max() < 0.02  # Bridge magnitudes


def _seg_dist(p, a, b):
    ab = b - a
    s = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-9), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + s * ab)))


@pytest.mark.slow
def test_batched_step_matches_single():
    keys = jax.random.split(jax.random.key(2), 3)
    scenes = jax.vmap(lambda k: protocol.sample_scene(k, 1, "objects"))(keys)
    states = reset_batch(keys, scenes)
    a = jnp.array(
        [[0.01, 0, -0.01, 0, 0, 0, 1], [0, 0.01, 0, 0, 0, 0, 0], [0, 0, 0.01, 0, 0, 0, 1]]
    )
    batched = jax.jit(jax.vmap(env.step))(states, a)
    for b in range(3):
        single = step(jax.tree.map(lambda x: x[b], states), a[b])  # noqa: B023
        jax.tree.map(lambda x, y: np.testing.assert_allclose(x[b], y), batched, single)  # noqa: B023


def test_bad_scene_arguments():
    with pytest.raises(ValueError, match="task"):
        env.make_scene(5)
    with pytest.raises(ValueError, match="unknown distractor"):
        env.make_scene(0, ["spaceship"])
    with pytest.raises(ValueError, match="unknown distractor"):
        env.make_scene(0, ["carrot"])  # a task object is not a distractor
    with pytest.raises(ValueError, match="unknown condition"):
        protocol.sample_scene(jax.random.key(0), 0, "fog")
