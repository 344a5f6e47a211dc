"""The batched-step benchmark: one row per B, reloadable, and the batched step it times is
the same step as the loop's (each episode's actions and decisions)."""

import json

import numpy as np
import pytest

from byovla_jax.bench.batched_step import StepBenchConfig, _episodes, run
from byovla_jax.factory import create_policy
from byovla_jax.step import act_batch


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="sizes"):
        StepBenchConfig(sizes=(0, 2))
    with pytest.raises(ValueError, match="condition"):
        StepBenchConfig(condition="kitchen")


@pytest.mark.slow
def test_run_writes_one_row_per_size_and_the_figure(tmp_path):
    cfg = StepBenchConfig(sizes=(1, 2), num_samples=1, repeats=1)
    result = run(cfg, tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["records"] == result["records"] and (tmp_path / "batched_step.png").exists()
    assert [r["episodes"] for r in saved["records"]] == [1, 2]
    for r in saved["records"]:
        assert r["batched_s"] > 0 and r["loop_s"] > 0 and r["regions_mean"] >= 1
        assert r["speedup"] == pytest.approx(r["loop_s"] / r["batched_s"])


@pytest.mark.slow
def test_the_timed_episodes_act_alike_batched_and_alone():
    policy = create_policy("kitchenette").policy
    cfg = StepBenchConfig(sizes=(2,), num_samples=1)
    ws, keys, frames, texts = _episodes(policy, cfg, 2)
    alone_ws, *_ = _episodes(policy, cfg, 2)
    together = act_batch(ws, keys, frames, texts, 1)
    for w, k, f, t, (a, edited, _) in zip(alone_ws, keys, frames, texts, together, strict=True):
        want_a, want_edited, _ = w.act(k, f, t, 1)
        np.testing.assert_array_equal(edited, want_edited)
        np.testing.assert_allclose(a, want_a, atol=1e-5, rtol=0)
