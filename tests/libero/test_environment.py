"""LIBERO behind the benchmark's environment interface, with its oracle parts built by the
library's registries (needs the ``libero`` extra; two libero_object environments)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from tests.libero.conftest import needs_libero

pytestmark = [needs_libero, pytest.mark.slow]


def test_the_seam_runs_two_trials_to_success_with_the_oracle_parts():
    from byovla_jax.benchmark.environment import Environment, trial_key
    from byovla_jax.editors.base import OBJECT_EDITORS
    from byovla_jax.editors.recolor import BACKGROUND_EDITORS
    from byovla_jax.libero.environment import LiberoEnvironment
    from byovla_jax.libero.expert import PickPlaceExpert
    from byovla_jax.libero.protocol import trial_root_key
    from byovla_jax.libero.vector import Trial
    from byovla_jax.localize.base import LOCALIZERS

    scenes = [Trial("libero_object", 0, init_state=i) for i in (10, 11)]
    keys = [trial_root_key("evaluation", 3, i) for i in (10, 11)]
    env = LiberoEnvironment(scenes, trials=[10, 11], root_keys=keys, size=64)
    assert isinstance(env, Environment)
    assert env.instructions[0] == "pick up the alphabet soup and place it in the basket"
    data = jax.random.key_data
    assert np.array_equal(
        data(trial_key(env.root_keys[1], "policy", 0)),
        data(trial_key(trial_root_key("evaluation", 3, 11), "policy", 0)),
    )  # a trial's keys are its own, whatever batch it runs in
    images = env.render()
    assert images.shape == (2, 64, 64, 3) and images.dtype == np.uint8
    frames = env.frames(images)
    regions = LOCALIZERS.create("oracle").localize(frames[0], env.instructions[0])
    names = {r.name for r in regions}
    assert "alphabet soup" not in names and "basket" not in names  # the goal's objects
    assert {"milk", "floor"} <= names
    milk = next(r for r in regions if r.name == "milk")
    edited = OBJECT_EDITORS.create("oracle")(frames[0], milk.mask)
    np.testing.assert_array_equal(edited, env.batch.envs[0].render_without(["milk_1"]))
    floor = next(r for r in regions if r.name == "floor")
    same, info = BACKGROUND_EDITORS.create("oracle")(
        None, None, frames[0], floor.mask, env.instructions[0], tau=0.1
    )
    assert info["outcome"] == "unchanged" and np.array_equal(same, images[0])
    experts = [PickPlaceExpert(e) for e in env.batch.envs]
    for _ in range(280):  # the expert closes the loop every step: chunks of one action
        if env.done.all():
            break
        env.step(np.stack([x.act() for x in experts])[:, None])  # [B, 1, 7]
    records = env.records()
    assert [r["success"] for r in records] == [True, True]
    assert [r["trial"] for r in records] == [10, 11] and records[0]["init_state"] == 10
    states = env.states()
    assert len(states) == 2 and states[0].state.dtype == np.float64
    assert states[1].scene == scenes[1]
    env.batch.close()
