import json

import pytest


@pytest.mark.slow
def test_demo_runs_end_to_end_and_writes_results(tmp_path):
    from byovla_jax.runs import demo
    demo.run(tmp_path, seed=0, selector="probe", steps=2, num_samples=2)
    saved = json.loads((tmp_path / "report.json").read_text())
    first, second = (f["report"] for f in saved["frames"])
    assert first["probed"] and not second["probed"]
    edited = {r["name"] for r in first["regions"] if r["edited"]}
    # The policy watches the top-left quadrant: the orange (inside it) goes, the others stay.
    assert "orange" in edited and not edited & {"blue towel", "spoon"}
    assert {"original.png", "edited_0.png", "edited_1.png"} <= {p.name for p in tmp_path.iterdir()}
    assert len(saved["frames"][0]["actions"]) == 2
