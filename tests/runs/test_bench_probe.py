import json

import numpy as np
import pytest

from byovla_jax.runs import bench_probe as bench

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
    assert measures == {"limit", "probe", "release", "colours", "release_colours", "step"}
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
    assert per["colours"] == colours["median_s"] / 3
