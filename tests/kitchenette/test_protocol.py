"""The benchmark protocol: held-out distractions stay out of training, the expert is clean,
conditions are paired, random streams are independent."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, expert, protocol, render
from byovla_jax.rng import name_id, named_key, named_keys


@pytest.fixture(scope="module")
def training_scenes():
    keys = jax.random.split(jax.random.key(0), 4000)
    tasks = jnp.arange(4000) % 2
    return jax.device_get(jax.jit(jax.vmap(protocol.training_scene))(keys, tasks))


def test_training_generator_never_produces_a_held_out_distraction(training_scenes):
    s = training_scenes
    present = np.asarray(s.distractors)
    assert not present[:, list(protocol.TEST_OBJECT_SLOTS)].any()
    assert not np.isin(s.wall_variant, protocol.TEST_WALLS).any()
    assert not np.isin(s.wall_variant, protocol.SCREENED_OUT_WALLS).any()
    assert not np.isin(s.counter_variant, protocol.TEST_SUPPORTS).any()
    # ... while covering the whole training distribution.
    assert set(np.unique(s.wall_variant)) == set(protocol.TRAIN_WALLS)
    assert set(np.unique(s.counter_variant)) == set(protocol.TRAIN_COUNTERS)
    assert present[:, list(protocol.TRAIN_CLUTTER_SLOTS)].any(0).all()
    counts = present.sum(1)
    assert set(np.unique(counts)) == set(range(protocol.TRAIN_CLUTTER_COUNT[1] + 1))
    nominal = (s.wall_variant == protocol.NOMINAL_WALL).mean()
    assert abs(nominal - protocol.TRAIN_NOMINAL_LOOK_PROB) < 0.04


def test_test_conditions_use_only_their_held_out_distraction():
    keys = jax.random.split(jax.random.key(1), 200)
    for cond in protocol.CONDITIONS:
        s = jax.device_get(jax.vmap(lambda k: protocol.sample_scene(k, 0, cond))(keys))  # noqa: B023
        d = np.asarray(s.distractors)
        walls, counters = set(np.unique(s.wall_variant)), set(np.unique(s.counter_variant))
        if cond == "objects":
            assert not d[:, list(protocol.TRAIN_CLUTTER_SLOTS)].any()
            lo, hi = protocol.TEST_OBJECT_COUNT
            assert d.sum(1).min() == lo and d.sum(1).max() == hi
        else:
            assert not d.any()
        assert walls == (set(protocol.TEST_WALLS) if cond == "background" else {0})
        assert counters == (set(protocol.TEST_SUPPORTS) if cond == "support" else {0})


def _noisy_demo(key, task, noise=0.004, steps=60):
    k_scene, k_reset, k_noise = named_keys(key, "scene", "reset", "execution_noise")
    state = env.reset(k_reset, protocol.training_scene(k_scene, task))

    def body(s, k):
        label = expert.expert_action(k, s, 0.0)
        o, g = env.object_slot_of(s), env.goal_slot_of(s)
        target = jnp.where(s.held >= 0, s.obj_pos[g, :2] - s.hold_offset, s.obj_pos[o, :2])
        in_descent = jnp.linalg.norm(target - s.gripper[:2]) < expert.COMMIT_RADIUS
        retry = ~s.gripper_open & (s.held < 0)  # a missed grasp may rise to try again
        nxt = env.step(s, label.at[:3].add(noise * jax.random.normal(k, (3,))))
        return nxt, (label, in_descent & ~retry & ~env.success(s), s.held >= 0)

    final, out = jax.lax.scan(body, state, jax.random.split(k_noise, steps))
    return (env.success(final), *out)


@pytest.mark.slow
def test_noisy_demos_never_reverse_a_descent():
    keys = jax.random.split(jax.random.key(3), 128)
    ok, labels, in_descent, holding = map(
        np.asarray, jax.jit(jax.vmap(_noisy_demo))(keys, jnp.arange(128) % 2)
    )
    assert ok.all()
    assert in_descent.any(1).all()  # every demo descends (twice: grasp and release)
    # Inside a descent the label never commands a rise ...
    assert labels[..., 2][in_descent].max() <= 0.0
    # ... and the gripper label never flips back open while the object is carried.
    for b in range(len(keys)):
        g = labels[b, :, 6][holding[b]]
        opened = np.flatnonzero(g > 0.5)
        assert len(opened) == 0 or (g[opened[0] :] > 0.5).all()


@pytest.mark.parametrize("condition", protocol.CONDITIONS)
@pytest.mark.slow
def test_expert_succeeds_under_the_protocol(condition):
    n = 100
    keys = protocol.episode_keys("evaluation", range(n))
    tasks = jnp.arange(n) % 2
    states = jax.vmap(env.reset)(
        keys, jax.vmap(lambda k, t: protocol.sample_scene(k, t, condition))(keys, tasks)
    )
    final, _, _ = jax.jit(jax.vmap(lambda k, s: expert.expert_rollout(k, s, protocol.HORIZON)))(
        keys, states
    )
    assert np.asarray(jax.vmap(env.success)(final)).mean() >= 0.99


def test_conditions_are_paired_frame_for_frame():
    key = protocol.episode_keys("evaluation", [5])[0]
    frames, labels, states = {}, {}, {}
    for cond in protocol.CONDITIONS:
        states[cond] = env.reset(key, protocol.sample_scene(key, 1, cond))
        frames[cond], labels[cond] = map(np.asarray, render.render_with_labels(states[cond]))
    base = states["nominal"]
    for s in states.values():  # same base scene: poses, lighting, camera noise
        for slot in (cat.TASKS[1].object_slot, cat.TASKS[1].goal_slot):
            np.testing.assert_array_equal(s.obj_pos[slot], base.obj_pos[slot])
        np.testing.assert_array_equal(s.light, base.light)
        np.testing.assert_array_equal(s.noise_key, base.noise_key)
    # The objects frame differs from the nominal one only where a distractor is seen.
    distractor = labels["objects"] >= cat.NUM_BACKGROUNDS + cat.NUM_TASK_SLOTS
    distractor &= labels["objects"] < cat.GRIPPER_LABEL
    assert distractor.any()
    diff = (frames["objects"] != frames["nominal"]).any(-1)
    assert not (diff & ~distractor).any()
    # Wall / counter changes touch only wall / counter pixels.
    wall = labels["nominal"] == cat.WALL
    diff = (frames["background"] != frames["nominal"]).any(-1)
    assert diff.any() and not (diff & ~wall).any()
    counter = labels["nominal"] == cat.COUNTER
    diff = (frames["support"] != frames["nominal"]).any(-1)
    assert diff.any() and not (diff & ~counter).any()


def test_named_streams_are_stable_and_independent():
    k = jax.random.key(0)
    a, b = named_keys(k, "a", "b")
    assert not np.array_equal(jax.random.key_data(a), jax.random.key_data(b))
    # Adding a stream never changes the others (unlike splits of different sizes).
    a2, _, b2 = named_keys(k, "a", "new", "b")
    np.testing.assert_array_equal(jax.random.key_data(a), jax.random.key_data(a2))
    np.testing.assert_array_equal(jax.random.key_data(b), jax.random.key_data(b2))
    np.testing.assert_array_equal(jax.random.key_data(named_key(k, "a")), jax.random.key_data(a))
    assert name_id("lighting") == name_id("lighting") != name_id("lighting2")
    with pytest.raises(ValueError, match="repeated"):
        named_keys(k, "a", "a")
    with pytest.raises(ValueError, match="non-empty"):
        named_key(k, "")


def test_seed_ranges_are_disjoint_and_checked():
    seeds = {s: protocol.episode_seed(s, 0) for s in protocol.SEED_RANGES}
    assert len(set(seeds.values())) == len(seeds)
    for split, r in protocol.SEED_RANGES.items():
        assert protocol.episode_seed(split, 9, seed=3) in r
    with pytest.raises(ValueError, match="episode index"):
        protocol.episode_seed("evaluation", protocol.RUN_STRIDE)
    with pytest.raises(ValueError, match="seed range"):
        protocol.episode_seed("evaluation", 0, seed=10_000)
    with pytest.raises(ValueError, match="unknown split"):
        protocol.episode_seed("test", 0)
    with pytest.raises(ValueError, match="unknown condition"):
        protocol.sample_scene(jax.random.key(0), 0, "fog")
