"""The LIBERO environment on MuJoCo (needs the ``libero`` extra; skipped without it).

One libero_object environment is made for the module (about 15 s on 2 cores).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.libero.conftest import needs_libero

pytestmark = [needs_libero, pytest.mark.slow]
SUITE, TASK = "libero_object", 0  # "pick up the alphabet soup and place it in the basket"


@pytest.fixture(scope="module")
def env(libero_envs):
    e = libero_envs(SUITE, TASK)
    e.reset(init_state=0)
    return e


def test_frames_are_liberos_camera_image_turned_upright(env):
    from libero.libero.envs import OffScreenRenderEnv

    from byovla_jax.libero.suites import init_states

    theirs = OffScreenRenderEnv(  # LIBERO as its users make it
        bddl_file_name=env.task.bddl_file, camera_heights=128, camera_widths=128
    )
    theirs.reset()
    raw = theirs.set_init_state(init_states(SUITE, TASK)[0])["agentview_image"]
    theirs.close()
    env.reset(init_state=0)
    env.inner.sim.set_state_from_flattened(init_states(SUITE, TASK)[0])  # before settling
    env.inner.sim.forward()
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, raw[::-1])  # LIBERO's raw image is upside down


def test_every_bddl_instance_is_a_named_region_and_the_goal_objects_are_relevant(env):
    env.reset(init_state=0)
    problem = env.inner.parsed_problem
    objects = {n for names in problem["objects"].values() for n in names}
    infos = {r.key: r for r in env.region_infos}
    assert objects <= set(infos)  # the floor is a BDDL fixture here: a background
    assert {k for k, r in infos.items() if r.relevant} == {"alphabet_soup_1", "basket_1"}
    assert {k for k, r in infos.items() if r.kind == "background"} == {"floor", "walls"}
    assert infos["alphabet_soup_1"].name == "alphabet soup"
    regions = env.regions()
    masks = np.stack([r.mask for r in regions])  # [R, H, W]
    assert masks.dtype == np.bool_ and masks.shape[1:] == (128, 128)
    assert masks.sum(0).max() == 1  # disjoint
    assert {r.info.key for r in regions} >= {"alphabet_soup_1", "basket_1", "floor"}
    assert regions[0].region.kind == "object" and regions[0].region.mask.shape == (128, 128)


def test_the_oracle_hides_a_region_and_restores_it(env):
    env.reset(init_state=0)
    before = env.render()
    regions = {r.info.key: r for r in env.regions()}
    edited = env.render_without(["milk_1"])
    changed = np.any(edited != before, axis=-1)  # [H, W]
    mask = regions["milk_1"].mask
    assert changed[mask].mean() > 0.9  # the milk is gone
    assert changed[~mask].mean() < 0.02  # little else moves (its shadow)
    np.testing.assert_array_equal(env.render(), before)  # the geoms are back
    with pytest.raises(KeyError, match="no regions \\['mug'\\]"):
        env.render_without(["mug"])


def test_resets_are_reproducible_and_sampled_scenes_vary(env):
    env.reset(init_state=3)
    a = env.render()
    env.reset(seed=7)
    b = env.render()
    env.reset(init_state=3)
    np.testing.assert_array_equal(env.render(), a)
    env.reset(seed=7)
    np.testing.assert_array_equal(env.render(), b)
    env.reset(seed=8)
    assert not np.array_equal(env.render(), b)
    assert env.t == 0 and not env.done and env.task.horizon == 280


def test_steps_proprio_and_the_horizon(env):
    env.reset(init_state=0)
    state = env.proprio()
    assert state.shape == (8,) and state.dtype == np.float32
    eef = env.data.site_xpos[env.inner.robots[0].eef_site_id]
    np.testing.assert_allclose(state[:3], eef, atol=1e-4)  # robosuite reads it a substep early
    env.step(np.array([0, 0, 1.0, 0, 0, 0, -1]))  # up
    env.step(np.array([0, 0, 1.0, 0, 0, 0, -1]))
    assert env.proprio()[2] > state[2] + 0.005 and env.t == 2
    env.t = env.task.horizon  # the horizon ends the episode; a step after it is refused
    assert env.done
    with pytest.raises(RuntimeError, match="step after the episode ended"):
        env.step(np.zeros(7))
