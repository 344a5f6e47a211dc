"""The RLDS writer: what it writes, the project's reader reads back (no LIBERO needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from byovla_jax.data import RLDSDataset, parse_feature_spec
from byovla_jax.data.features import FeatureSpec
from byovla_jax.data.rlds_writer import ShardedWriter, encode_episode, features_json

SPECS = [
    FeatureSpec("steps/observation/image", "image", "uint8", (5, 7, 3), "png", True),
    FeatureSpec("steps/observation/state", "tensor", "float32", (3,), "none", True),
    FeatureSpec("steps/action", "tensor", "float32", (7,), "none", True),
    FeatureSpec("steps/is_first", "tensor", "bool", (), "none", True),
    FeatureSpec("steps/reward", "tensor", "float32", (), "none", True),
    FeatureSpec("steps/language_instruction", "text", "str", (), "utf-8", True),
    FeatureSpec("episode_metadata/seed", "tensor", "int64", (), "none", False),
    FeatureSpec("episode_metadata/task", "text", "str", (), "utf-8", False),
]


def _episode(rng, steps: int, seed: int) -> dict:
    return {
        "steps/observation/image": rng.integers(0, 256, (steps, 5, 7, 3), dtype=np.uint8),
        "steps/observation/state": rng.normal(size=(steps, 3)).astype(np.float32),
        "steps/action": rng.normal(size=(steps, 7)).astype(np.float32),
        "steps/is_first": np.arange(steps) == 0,
        "steps/reward": (np.arange(steps) == steps - 1).astype(np.float32),
        "steps/language_instruction": ["put the soup in the basket"] * steps,
        "episode_metadata/seed": seed,
        "episode_metadata/task": "libero_object/0",
    }


def test_features_json_is_the_inverse_of_the_readers_parser():
    assert parse_feature_spec(features_json(SPECS)) == {s.key: s for s in SPECS}


def test_shards_round_trip_through_the_reader(tmp_path):
    rng = np.random.default_rng(0)
    lengths = [[3, 5], [1]]  # odd step counts, a one-step episode
    truth = []
    writer = ShardedWriter(tmp_path / "toy" / "1.0.0", "toy", SPECS, num_shards=2)
    for shard, steps in enumerate(lengths):
        eps = [_episode(rng, t, 10 * shard + i) for i, t in enumerate(steps)]
        assert not writer.done(shard)
        assert writer.write(shard, eps) == len(eps)
        assert writer.done(shard)
        truth += eps
    info = writer.finish()
    assert info["splits"][0]["shardLengths"] == ["2", "1"]
    got = list(RLDSDataset(tmp_path / "toy"))
    assert len(got) == 3 and RLDSDataset(tmp_path / "toy").num_episodes == 3
    for want, ep in zip(truth, got, strict=True):
        for key, value in want.items():
            rel = key.split("/", 1)[1]
            have = ep.steps[rel] if key.startswith("steps/") else ep.metadata[rel]
            if key.endswith("language_instruction"):
                assert list(have) == value
            else:
                np.testing.assert_array_equal(have, value)  # PNG and float32 are exact


def test_partial_dataset_is_readable_and_a_torn_shard_is_not_done(tmp_path):
    rng = np.random.default_rng(1)
    writer = ShardedWriter(tmp_path / "1.0.0", "toy", SPECS, num_shards=3)
    writer.write(1, [_episode(rng, 2, 0)])
    assert [e.num_steps for e in RLDSDataset(tmp_path / "1.0.0")] == [2]  # found by name
    with pytest.raises(ValueError, match="not written yet"):
        writer.finish()
    path = writer.shard_path(1)
    data = open(path, "rb").read()
    open(path, "wb").write(data[:-3])  # a crash mid-write leaves no such file; a copy might
    assert not writer.done(1)


def test_mismatched_episodes_and_specs_are_refused(tmp_path):
    rng = np.random.default_rng(2)
    specs = {s.key: s for s in SPECS}
    ep = _episode(rng, 3, 0)
    with pytest.raises(ValueError, match="missing \\['episode_metadata/task'\\]"):
        encode_episode({k: v for k, v in ep.items() if k != "episode_metadata/task"}, specs)
    ep["steps/action"] = ep["steps/action"][:2]
    with pytest.raises(ValueError, match="disagree on the number of steps"):
        encode_episode(ep, specs)
    ShardedWriter(tmp_path, "toy", SPECS, num_shards=1)
    with pytest.raises(ValueError, match="other features"):
        ShardedWriter(tmp_path, "toy", SPECS[:2], num_shards=1)
    assert json.load(open(tmp_path / "features.json"))["featuresDict"]
