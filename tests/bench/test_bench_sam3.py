"""The SAM3 detect-vs-track benchmark on the tiny random checkpoint: it runs and reports."""

from __future__ import annotations

import json

import pytest

from byovla_jax.bench.sam3 import Sam3BenchConfig, run


def test_tiny_bench_writes_detect_and_track_times(tmp_path):
    pytest.importorskip("torch")
    cfg = Sam3BenchConfig(sizes=("tiny",), frames=4, redetect_every=2, threads=1)
    report = run(cfg, tmp_path)
    (row,) = json.loads((tmp_path / "bench_sam3.json").read_text())["results"]
    assert row == report["results"][0] and row["size"] == "tiny" and row["image_size"] == 56
    # frames: detect, track, detect, track; the first is the warm-up
    assert len(row["detect_ms_all"]) == 1 and len(row["track_ms_all"]) == 2
    for k in ("detect", "track", "vision"):
        assert row[f"{k}_ms_median"] > 0 and row[f"{k}_cpu_ms_median"] > 0
    with pytest.raises(ValueError, match="unknown size"):
        run(Sam3BenchConfig(sizes=("huge",)), tmp_path)
