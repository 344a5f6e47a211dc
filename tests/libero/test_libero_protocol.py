"""LIBERO's protocol: which scene and which keys each trial gets (no LIBERO needed)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from byovla_jax.libero import protocol


def _shifted(suite, task):  # a distractor suite that orders its tasks differently
    return (task + 3) % 10


def test_trial_i_is_the_same_task_and_state_index_in_every_condition():
    for i in (0, 7, 13, 99):
        nominal = protocol.trial_scene("screening", "nominal", i)
        mug = protocol.trial_scene("screening", "with_mug", i, task_of=_shifted)
        assert nominal.suite == "libero_object" and mug.suite == "libero_object_with_mug"
        assert nominal.task_id == i % 10 and mug.task_id == (i % 10 + 3) % 10
        assert nominal.init_state == mug.init_state == 5 + i // 10
        floor = protocol.trial_scene("screening", "floor", i)
        assert floor == nominal.__class__(**{**vars(nominal), "floor": protocol.FLOOR_RGBA})
        assert nominal.floor is None and mug.floor is None


def test_the_splits_use_disjoint_bundled_states():
    states = [set(protocol.SPLIT_STATES[s]) for s in ("calibration", "screening", "evaluation")]
    assert set.union(*states) == set(range(50)) and sum(map(len, states)) == 50
    assert protocol.split_trials("evaluation") == 350
    last = protocol.trial_scene("evaluation", "nominal", 349)
    assert last.init_state == 49 and last.task_id == 9
    with pytest.raises(ValueError, match="the screening split has trials 0..99, got 100"):
        protocol.trial_scene("screening", "nominal", 100)
    with pytest.raises(ValueError, match="unknown LIBERO split 'train'"):
        protocol.trial_scene("train", "nominal", 0)
    with pytest.raises(ValueError, match="unknown LIBERO condition 'with_milk'"):
        protocol.trial_scene("screening", "with_milk", 0)


def test_a_trials_keys_depend_on_its_split_seed_and_index_only():
    data = jax.random.key_data
    key = protocol.trial_root_key("evaluation", 0, 3)
    assert np.array_equal(data(key), data(protocol.trial_root_key("evaluation", 0, 3)))
    others = [
        protocol.trial_root_key("screening", 0, 3),
        protocol.trial_root_key("evaluation", 1, 3),
        protocol.trial_root_key("evaluation", 0, 4),
    ]
    assert all(not np.array_equal(data(key), data(k)) for k in others)


def test_the_declared_methods_are_the_benchmarks():
    from byovla_jax.benchmark.methods import METHODS

    assert set(protocol.METHODS) | set(protocol.VARIANTS) <= set(METHODS)
