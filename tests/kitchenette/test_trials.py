"""One trial, one state: every caller resets trial i of a split to exactly the same state.

The references below are the conventions each caller wrote out for itself before
``trials.py`` existed (the committed benchmark's episodes were run with the evaluation's);
the states must agree bit for bit, so those episodes re-run identically.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, trials
from byovla_jax.kitchenette.frames import source_state
from byovla_jax.kitchenette.robot import KitchenetteRobot

TRIALS = [0, 1, 3, 17, 42, 99]


def assert_same_state(a, b):
    leaves_a, leaves_b = jax.tree.leaves(jax.device_get(a)), jax.tree.leaves(jax.device_get(b))
    assert len(leaves_a) == len(leaves_b)
    for x, y in zip(leaves_a, leaves_b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def row(states, b):
    return jax.tree.map(lambda x: x[b], states)


def evaluation_reference(split, indices, seed, condition):
    """The evaluation's reset of one task's trials: two jitted, vmapped steps."""
    keys = jnp.stack([jax.random.key(protocol.episode_seed(split, i, seed)) for i in indices])
    tasks = jnp.asarray([i % 2 for i in indices], jnp.int32)
    scenes = jax.jit(
        jax.vmap(lambda k, t: protocol.sample_scene(k, t, condition))  # noqa: B023
    )(keys, tasks)
    return jax.jit(jax.vmap(env.reset))(keys, scenes)


@pytest.mark.parametrize(
    "condition",
    ["objects", pytest.param("nominal", marks=pytest.mark.slow)]
    + [pytest.param(c, marks=pytest.mark.slow) for c in ("background", "support")],
)
def test_every_caller_gets_the_evaluations_states(condition):
    for task in (0, 1):
        idx = [i for i in TRIALS if i % 2 == task]
        want = evaluation_reference("evaluation", idx, 0, condition)
        assert_same_state(trials.trial_states("evaluation", idx, 0, condition), want)
        for b, i in enumerate(idx):
            state = row(want, b)
            assert_same_state(trials.trial_state("evaluation", i, 0, condition), state)
            if b == 0:  # the removal analysis reset each trial eagerly from its root key
                root = protocol.episode_keys("evaluation", [i], 0)[0]
                eager = env.reset(root, protocol.sample_scene(root, task, condition))
                assert_same_state(eager, state)
            # The robot is given the integer episode seed and the task.
            robot = KitchenetteRobot(protocol.episode_seed("evaluation", i), task, condition)
            assert_same_state(robot.state, state)
            # The sweep's frame source with the evaluation split.
            assert_same_state(source_state("evaluation", 0, i, condition), state)


def test_other_runs_and_splits_follow_the_protocols_seeds():
    want = evaluation_reference("screening", [5], 2, "objects")
    assert_same_state(trials.trial_state("screening", 5, 2, "objects"), row(want, 0))
    # The calibration frames: the training distribution, reset with the root key.
    root = protocol.episode_keys("calibration", [4], 0)[0]
    calib = env.reset(root, protocol.training_scene(root, 0))
    assert_same_state(source_state("calibration", 0, 4, "objects"), calib)
    assert_same_state(trials.trial_state("calibration", 4, 0, trials.TRAINING), calib)


def test_frames_without_a_split_keep_their_own_keys():
    """Not protocol trials: a scene key and a reset key split from fold_in(key(seed), e)."""
    k_scene, k_reset = jax.random.split(jax.random.fold_in(jax.random.key(7), 3))
    want = env.reset(k_reset, protocol.sample_scene(k_scene, 1, "background"))
    assert_same_state(source_state("", 7, 3, "background"), want)
    assert int(source_state("", 7, 3, "background").scene.task) == 1


def test_conditions_share_the_trials_base_scene():
    nominal = trials.trial_state("evaluation", 17, 0, "nominal")
    wall = trials.trial_state("evaluation", 17, 0, "background")
    np.testing.assert_array_equal(nominal.obj_pos[:4], wall.obj_pos[:4])  # task pair
    np.testing.assert_array_equal(nominal.light, wall.light)
    assert int(nominal.scene.wall_variant) != int(wall.scene.wall_variant)
    assert [trials.trial_task(i) for i in range(4)] == [0, 1, 0, 1]


def test_object_goal_distance_batched_and_single():
    states = trials.trial_states("evaluation", [0, 2, 4], 0, "objects")
    host = jax.device_get(states)
    d = trials.object_goal_distance(host)
    assert d.shape == (3,) and d.dtype == np.float32
    for b in range(3):
        s = row(host, b)
        pos, task = np.asarray(s.obj_pos), cat.TASKS[0]
        want = np.linalg.norm(pos[task.object_slot, :2] - pos[task.goal_slot, :2])
        assert trials.object_goal_distance(s) == want == d[b]
    one = trials.trial_state("evaluation", 1, 0, "nominal")  # task 1
    pos, task = np.asarray(one.obj_pos), cat.TASKS[1]
    want = np.linalg.norm(pos[task.object_slot, :2] - pos[task.goal_slot, :2])
    assert trials.object_goal_distance(one) == want
    assert 0.05 < float(want) < 0.25


def test_bad_trials_are_clear_errors():
    with pytest.raises(ValueError, match="unknown condition 'fog'"):
        trials.trial_state("evaluation", 0, 0, "fog")
    with pytest.raises(ValueError, match="unknown split 'tuning'"):
        trials.trial_state("tuning", 0, 0, "nominal")
    with pytest.raises(ValueError, match="at least one trial"):
        trials.trial_states("evaluation", [], 0, "nominal")
    with pytest.raises(ValueError, match="episode index"):
        trials.trial_state("evaluation", protocol.RUN_STRIDE, 0, "nominal")
