"""A batch of LIBERO episodes driven by the scripted expert (needs the ``libero`` extra).

Two libero_object environments (about 30 s to make on 2 cores) run two sampled training
scenes to the end: both succeed by LIBERO's own check, and the finished one stays frozen.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.libero.conftest import needs_libero

pytestmark = [needs_libero, pytest.mark.slow]


def test_a_batch_of_sampled_scenes_solved_by_the_expert():
    from byovla_jax.libero.expert import PickPlaceExpert
    from byovla_jax.libero.vector import LiberoBatch, Trial

    batch = LiberoBatch(image_size=64)
    trials = [Trial("libero_object", 2, seed=11), Trial("libero_object", 2, seed=12)]
    batch.reset(trials)
    assert batch.size == 2 and batch.instructions[0].startswith("pick up the salad dressing")
    assert batch.render().shape == (2, 64, 64, 3) and batch.proprio().shape == (2, 8)
    experts = [PickPlaceExpert(e) for e in batch.envs]
    finished_at = {}
    while not batch.done.all():
        actions = np.stack([x.act() for x in experts])  # [B, 7]
        done = batch.step(actions)
        for b in np.flatnonzero(done):
            finished_at.setdefault(int(b), int(batch.steps[b]))
    assert batch.success.tolist() == [True, True]
    assert batch.steps.tolist() == [finished_at[0], finished_at[1]]  # frozen once done
    assert all(t < 200 for t in batch.steps)
    regions = batch.regions()
    assert {r.info.key for r in regions[0] if r.info.relevant} == {"salad_dressing_1", "basket_1"}
    edited = batch.render_without([["milk_1"], []])
    np.testing.assert_array_equal(edited[1], batch.render()[1])
    batch.reset([Trial("libero_object", 2, init_state=4)])  # reuses a pooled environment
    assert batch.size == 1 and batch.steps.tolist() == [0]
    batch.close()
