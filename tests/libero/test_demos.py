"""Expert demonstrations as RLDS shards, read back by the project's reader.

The shard plan and seeds run anywhere; the collection needs the ``libero`` extra (one
libero_object environment, two short episodes at 32 px: about 40 s on 2 cores).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from byovla_jax.data import RLDSDataset
from byovla_jax.libero import demos
from tests.libero.conftest import needs_libero


def test_shard_plan_and_scene_seeds():
    plans = demos.plan_shards([3, 5], episodes_per_task=7, per_shard=3)
    assert [(p.index, p.task_id, p.shard_in_task, p.count) for p in plans] == [
        (0, 3, 0, 3),
        (1, 3, 1, 3),
        (2, 3, 2, 1),
        (3, 5, 0, 3),
        (4, 5, 1, 3),
        (5, 5, 2, 1),
    ]
    seeds = {demos.scene_seed(0, t, j, a) for t in range(3) for j in range(3) for a in range(3)}
    assert len(seeds) == 27 and demos.scene_seed(0, 1, 2, 0) == demos.scene_seed(0, 1, 2, 0)
    with pytest.raises(ValueError, match="positive"):
        demos.plan_shards([0], episodes_per_task=0, per_shard=1)


@needs_libero
@pytest.mark.slow
def test_collection_writes_readable_shards_and_resumes(tmp_path):
    from byovla_jax.libero.collect import CollectConfig, collect, dataset_dir

    config = CollectConfig(
        suite="libero_object",
        episodes_per_task=2,
        episodes_per_shard=1,
        tasks=(0,),
        image_size=32,
    )
    summary = collect(config, str(tmp_path), progress=False)
    assert summary["shards"] == 2 and summary["written"] == 2
    episodes = list(RLDSDataset(dataset_dir(config, str(tmp_path))))
    assert len(episodes) == 2
    for ep in episodes:
        t = ep.num_steps
        assert 50 < t < 280
        assert ep.steps["observation/image"].shape == (t, 32, 32, 3)
        assert ep.steps["observation/state"].shape == (t, 8)
        assert ep.steps["action"].shape == (t, 7)
        assert np.abs(ep.steps["action"]).max() <= 1.0
        assert ep.steps["is_terminal"][-1] and ep.steps["reward"].sum() == 1.0  # a success
        assert ep.instruction == "pick up the alphabet soup and place it in the basket"
        assert ep.metadata["task_id"] == 0 and ep.metadata["suite"] == "libero_object"
    assert episodes[0].metadata["seed"] != episodes[1].metadata["seed"]
    log = [json.loads(x) for x in open(tmp_path / "collection.jsonl")]
    assert [r["shard"] for r in log] == [0, 1]
    again = collect(config, str(tmp_path), progress=False)  # every shard done: nothing to do
    assert again["written"] == 0 and len(open(tmp_path / "collection.jsonl").readlines()) == 2
