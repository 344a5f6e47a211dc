"""The serving benchmark's throughput mode: rounds over the client counts, written to JSON."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_throughput_rounds_are_written_with_within_round_ratios(tmp_path):
    out = tmp_path / "throughput.json"
    cmd = [sys.executable, str(REPO / "experiments" / "bench_serving.py"), "--mode=throughput",
           "--clients=2,1", "--steps=3", "--warm_steps=1", "--rounds=2", "--platform=cpu",
           f"--out={out}"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=REPO)
    assert done.returncode == 0, done.stderr[-3000:]
    saved = json.loads(out.read_text())
    assert saved["settings"]["rounds"] == 2 and saved["settings"]["clients"] == [1, 2]
    for mode in ("raw", "raw_max_batch_1", "byovla"):
        one, two, batches = saved["modes"][mode]
        assert [one["clients"], two["clients"]] == [1, 2]
        assert one["ratio_to_one"]["rounds"] == [1.0, 1.0]
        for row in (one, two):
            assert len(row["rounds_steps_per_s"]) == 2
            assert row["steps_per_s"] in row["rounds_steps_per_s"]  # the median round's row
            assert row["steps"] == 3 * row["clients"]
        ratios = [b / a for a, b in zip(one["rounds_steps_per_s"], two["rounds_steps_per_s"],
                                        strict=True)]  # fmt: skip
        assert two["ratio_to_one"]["rounds"] == pytest.approx(ratios)
        assert two["ratio_to_one"]["min"] <= two["ratio_to_one"]["median"]
        assert "server_batches" in batches
    assert "x one range" in done.stdout
    alone = saved["raw_step_batch_ms"]  # the server alone, per batch size
    assert set(alone) >= {"1", "2"} and all(t["min_ms"] <= t["median_ms"] for t in alone.values())
