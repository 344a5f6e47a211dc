import json

import numpy as np
import pytest

from byovla_jax.bench import probe as bench
from byovla_jax.bench.probe_report import summarise

pytestmark = pytest.mark.slow


def test_benchmark_bookkeeping_in_a_tiny_configuration(tmp_path):
    cfg = bench.BenchConfig(
        models=("analytic",),
        regions=(7, 8),
        samples=(2,),
        grid="full",
        release="cross",
        candidates=3,
        repeats=2,
        warmup=0,
        image_size=33,
    )
    bench.run(cfg, tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert (tmp_path / "probe_times.png").stat().st_size > 0
    recs = saved["records"]
    measures = {r["measure"] for r in recs}
    assert measures == {
        "matmul", "limit", "probe", "release", "colours", "colours_batched", "release_colours",
        "step",
    }  # fmt: skip
    for r in recs:
        assert (
            len(r["times_s"]) == 2 and r["median_s"] == np.median(r["times_s"]) and r["first_s"] > 0
        )
    probes = {(r["R"], r["K"]): r for r in recs if r["measure"] == "probe"}
    assert set(probes) == {(7, 2), (8, 2)}
    for k in (2,):
        # R = 7 and R = 8 share the padding bucket 8: one compilation for both.
        assert probes[(7, k)]["new_traces"] == 1 and probes[(8, k)]["new_traces"] == 0
        assert probes[(7, k)]["batch_rows"] == probes[(8, k)]["batch_rows"] == 9
    release = {(r["R"], r["K"]): r for r in recs if r["measure"] == "release"}
    assert release[(7, 2)]["batch_rows"] == 8 * 2
    summary = saved["summary"]["analytic"]
    row = next(t for t in summary["table"] if (t["R"], t["K"]) == (7, 2))
    assert row["probe_over_limit"] == row["probe_s"] / row["limit_s"]
    assert row["release_over_probe"] == row["release_s"] / row["probe_s"]
    per = summary["colour_search_per_colour_s"]
    colours = next(r for r in recs if r["measure"] == "colours")
    assert per["colours"] == colours["median_s"] / 1  # one candidate per call
    batched = next(r for r in recs if r["measure"] == "colours_batched")
    assert per["colours_batched"] == batched["median_s"] / 3
    # The step: every stage timed; the first colour passes (search tau inf), one per call.
    step = summary["step"]
    assert set(step["stages_s"]) == {"probe", "inpaint", "colour_search", "act", "other"}
    assert all(v >= 0 for k, v in step["stages_s"].items() if k != "other")
    # R = 7 regions alternate object, background: 3 backgrounds, each passing at once.
    assert step["colours_tried"] == [1] * 3 and step["search_outcomes"] == ["passed"] * 3
    assert step["over_limit"] == step["median_s"] / row["limit_s"]
    matmul = next(r for r in recs if r["measure"] == "matmul")
    assert summary["matmul_gflops"] == matmul["flops"] / matmul["median_s"] / 1e9 > 0
    assert summary["limit_gflops"] is None  # the analytic policy has no FLOP count
    assert set(summary["targets_met"]) == {
        "probe_over_limit_<=1.1", "release_over_probe_>=6", "step_over_limit_<=2.5",
        "limit_over_matmul_>=0.75",
    }  # fmt: skip


def test_ratios_of_medians_minima_and_rounds():
    """Hand-made timings at R = K = 5: a machine twice as slow in round 2 for both items
    leaves the paired ratio at its true value, while medians and minima mix the rounds."""

    def rec(measure, times, r=5, k=5, **extra):
        return dict(
            model="m", measure=measure, R=r, K=k, times_s=times,
            median_s=float(np.median(times)), min_s=min(times), **extra,
        )  # fmt: skip

    recs = [
        rec("matmul", [1.0, 2.0, 1.0], r=None, k=None, flops=100.0),
        rec("limit", [1.0, 2.0, 1.2], k=None, flops=60.0),
        rec("probe", [1.1, 2.2, 1.5], new_traces=1),
        rec("release", [6.6, 13.2, 6.0]),
    ]
    s = summarise(recs)["m"]
    paired = s["ratios_paired"]
    assert paired["probe_over_limit"] == pytest.approx(1.1)  # rounds: 1.1, 1.1, 1.25
    assert paired["release_over_probe"] == pytest.approx(6.0)  # 6, 6, 4
    assert paired["limit_over_matmul"] == pytest.approx(0.6)  # 0.6 * (1, 1, 1 / 1.2)
    assert s["ratios"]["probe_over_limit"] == pytest.approx(1.5 / 1.2)
    assert s["ratios_of_minima"]["release_over_probe"] == pytest.approx(6.0 / 1.1)
