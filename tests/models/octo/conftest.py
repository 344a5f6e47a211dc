"""A tiny, freshly initialised Octo (odd sizes, 48x48 primary / 32x32 wrist images)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from byovla_jax.models.octo import OctoModel, get_config, make_example_batch

STATS = {
    "bridge_dataset": {
        "action": {
            "mean": [0.01, -0.02, 0.03, 0.0, 0.1, -0.1, 0.5],
            "std": [0.5, 0.25, 2.0, 1.0, 0.1, 0.3, 0.5],
            "p01": [-1.0] * 7,
            "p99": [1.0] * 7,
            "mask": [True] * 6 + [False],
        },
        "num_transitions": 10,
    },
    "other": {"action": {"mean": [0.0] * 7, "std": [1.0] * 7}},
}


def _word_tokenizer(text: str):
    """A deterministic toy tokenizer: word -> id in [2, 99), EOS 1."""
    ids = [2 + sum(map(ord, w)) % 97 for w in text.lower().split()] + [1]
    return ids, [1] * len(ids)


@pytest.fixture(scope="session")
def word_tokenizer():
    return _word_tokenizer


@pytest.fixture(scope="session")
def tiny_model() -> OctoModel:
    config = get_config("octo-tiny")
    eb = make_example_batch(config, {"image_primary": 48, "image_wrist": 32}, window=2)
    return OctoModel.from_config(config, eb, jax.random.key(3), dataset_statistics=STATS)


@pytest.fixture(scope="session")
def tiny_inputs(tiny_model):
    rs = np.random.RandomState(0)
    obs = {
        "image_primary": rs.randint(0, 256, (3, 2, 48, 48, 3)).astype(np.uint8),
        "image_wrist": rs.randint(0, 256, (3, 2, 32, 32, 3)).astype(np.uint8),
        "timestep_pad_mask": np.array([[True, True], [False, True], [True, True]]),
        "pad_mask_dict": {
            "image_primary": np.ones((3, 2), bool),
            "image_wrist": np.array([[True, True], [False, False], [True, True]]),
        },
    }
    ids = np.zeros((3, 16), np.int32)
    ids[:, :4] = [[5, 7, 9, 1], [11, 13, 1, 0], [3, 1, 0, 0]]
    tasks = tiny_model.create_tasks(
        language={"input_ids": ids, "attention_mask": (ids > 0).astype(np.int32)}
    )
    return obs, tasks
