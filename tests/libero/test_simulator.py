"""LIBERO as the benchmark's Simulator: the protocol's trials, paired across conditions, and
the removal analysis' counterfactual renders (needs the ``libero`` extra)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.libero.conftest import needs_libero

pytestmark = [needs_libero, pytest.mark.slow]


@pytest.fixture(scope="module")
def libero():
    from byovla_jax.libero.simulator import Libero

    sim = Libero()
    yield sim
    sim.close()


def test_a_trial_is_the_same_task_and_state_in_every_condition(libero):
    from byovla_jax.benchmark.environment import Simulator

    assert isinstance(libero, Simulator)
    nominal = libero.environment("screening", 0, "nominal", [3], 128)
    text = nominal.instructions[0]
    assert not any("mug" in r.info.name for r in nominal.batch.envs[0].regions())
    mug = libero.environment("screening", 0, "with_mug", [3], 128)  # the same pool of envs
    # the matched task of the distractor suite, with the nominal words (its own drop "up")
    assert mug.instructions == [text] == ["pick up the bbq sauce and place it in the basket"]
    assert mug.batch.envs[0].task.instruction == "pick the bbq sauce and place it in the basket"
    assert [s.init_state for s in (nominal.scenes[0], mug.scenes[0])] == [5, 5]
    assert mug.scenes[0].suite == "libero_object_with_mug"
    assert any("mug" in r.info.name for r in mug.batch.envs[0].regions())
    # one suite's environments at a time (each holds about 1 GB): the nominal one is closed
    assert mug.batch.pooled == [("libero_object_with_mug", mug.scenes[0].task_id)]


def test_removal_frames_rerender_the_state_without_each_object(libero):
    from byovla_jax.benchmark.environment import SET_NAME, trial_key

    env = libero.environment("screening", 0, "with_mug", [3], 128)
    env.step(np.zeros((1, 4, 7), np.float32))  # a later state than the reset's
    states = env.states()
    image = env.render()[0]
    key = trial_key(env.root_keys[0], "edit", 0)
    [frame] = libero.removal_frames([key], states, 128, env.instructions)
    np.testing.assert_array_equal(frame.image, image)  # the saved state, rendered again
    names = [c[0].name for c in frame.cases]
    assert names[-1] == SET_NAME and len(names) >= 3
    mug = next(i for i, n in enumerate(names) if "mug" in n)
    rows = len(frame.cases) + 2
    images = libero.counterfactual_images([frame], rows)
    assert images.shape == (1, rows, 128, 128, 3)
    np.testing.assert_array_equal(images[0, 0], image)
    np.testing.assert_array_equal(images[0, -1], image)  # padding repeats the frame
    region = frame.cases[mug][0]
    assert (images[0, 1 + mug] != image)[region.mask].any()  # the mug's pixels changed
    assert not (images[0, 1 + mug] != image)[~region.mask].any(axis=-1).mean() > 0.2


def test_the_floor_condition_recolours_the_floor_and_the_oracle_restores_it(libero):
    from byovla_jax.benchmark.environment import trial_key
    from byovla_jax.libero.environment import ORACLE

    nominal = libero.environment("screening", 0, "nominal", [4], 128).render()[0]
    env = libero.environment("screening", 0, "floor", [4], 128)
    image = env.render()[0]
    [frame] = env.frames(image[None])
    regions = ORACLE.localizer().localize(frame, env.instructions[0])
    floor = next(r for r in regions if r.name == "floor")
    assert (image != nominal)[floor.mask].any(axis=-1).mean() > 0.9  # a held-out look
    edited, info = ORACLE.background_editor()(None, None, frame, floor.mask, "", tau=0.1)
    assert info["outcome"] == "oracle"
    assert (edited == nominal)[floor.mask].all(axis=-1).mean() > 0.99  # the nominal floor
    np.testing.assert_array_equal(edited[~floor.mask], image[~floor.mask])
    key = trial_key(env.root_keys[0], "edit", 0)
    [removal] = libero.removal_frames([key], env.states(), 128, env.instructions)
    names = [c[0].name for c in removal.cases]
    assert "floor" in names
    images = libero.counterfactual_images([removal], len(names) + 1)
    restored = images[0, 1 + names.index("floor")]
    assert (restored == nominal)[floor.mask].all(axis=-1).mean() > 0.99


def test_the_oracle_editors_compose_objects_hidden_then_the_floor_restored(libero):
    """BYOVLA edits objects, then surfaces, each on the last one's output: the background
    oracle still reads the frame's truth and keeps the hidden objects hidden."""
    from byovla_jax.libero.environment import ORACLE

    env = libero.environment("screening", 0, "floor", [4], 128)
    image = env.render()[0]
    [frame] = env.frames(image[None])
    regions = ORACLE.localizer().localize(frame, env.instructions[0])
    objects = [r for r in regions if r.kind == "object"]
    floor = next(r for r in regions if r.name == "floor")
    union = np.logical_or.reduce([r.mask for r in objects])
    no_objects = ORACLE.object_editor()(frame, union)
    assert (no_objects != image)[union].any(axis=-1).mean() > 0.5  # the objects are gone
    edited, info = ORACLE.background_editor()(None, None, no_objects, floor.mask, "", tau=0.1)
    assert info["outcome"] == "oracle"
    np.testing.assert_array_equal(edited[~floor.mask], no_objects[~floor.mask])
    assert (edited != no_objects)[floor.mask].any(axis=-1).mean() > 0.9  # the floor restored
