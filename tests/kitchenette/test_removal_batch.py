"""The removal analysis' batch: each frame's rows equal the frame's own rows, alone."""

import math

import pytest

from byovla_jax.benchmark import removal
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import trials
from byovla_jax.kitchenette.environment import KITCHENETTE
from experiments.configs import kitchenette_eval as eval_configs

# Frames of both tasks and of every distraction condition, and a nominal frame (no rows).
FRAMES = [(0, "objects"), (1, "background"), (3, "objects"), (2, "support"), (5, "nominal")]


def _same_row(batch: dict, alone: dict) -> None:
    assert batch.keys() == alone.keys()
    for field, value in alone.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(batch[field]), field
        elif isinstance(value, float):
            # The frames are rows of one vmapped program: float rounding only.
            assert batch[field] == pytest.approx(value, rel=1e-4, abs=1e-7), field
        else:
            assert batch[field] == value, field  # names, kinds, areas, the selections


@pytest.mark.slow
def test_a_batch_of_frames_gives_each_frame_its_own_rows(shipped_policy):
    policy = shipped_policy
    config = eval_configs.get_config("smoke")
    indices = [i for i, _ in FRAMES]
    roots = trials.trial_keys(config.split, indices, config.seed)
    keys = [removal.probe_key(root) for root in roots]
    states = [trials.trial_state(config.split, i, config.seed, c) for i, c in FRAMES]
    texts = [cat.INSTRUCTIONS[trials.trial_task(i)] for i in indices]
    size = policy.image_size[0]
    batch = removal.batch_rows(policy, keys, states, size, texts, config, KITCHENETTE)
    assert len(batch) == len(FRAMES) and batch[-1] == []  # the nominal frame has no rows
    for f, rows in enumerate(batch):
        alone = removal.frame_rows(policy, keys[f], states[f], size, texts[f], config, KITCHENETTE)
        assert [r["region"] for r in rows] == [r["region"] for r in alone]
        for b, a in zip(rows, alone, strict=True):
            _same_row(b, a)
    kinds = {r["kind"] for rows in batch for r in rows}
    assert kinds == {"object", "object_set", "background"}
    with pytest.raises(ValueError, match="as many"):
        removal.batch_rows(policy, keys, states[:2], size, texts, config, KITCHENETTE)
