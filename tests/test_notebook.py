"""The analysis notebook runs to completion on small results, and without them."""

from __future__ import annotations

import json
import pathlib
import re

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

from byovla_jax.benchmark.removal import summarize  # noqa: E402
from byovla_jax.sweep.calibrate import run_calibration  # noqa: E402
from byovla_jax.sweep.results import ResultsFile  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOK = REPO / "notebooks" / "analysis.ipynb"


def _run(env: dict[str, str], monkeypatch) -> str:
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}
    )
    try:
        client.execute()
    except nbclient.exceptions.DeadKernelError as e:  # pragma: no cover - environment
        pytest.fail(f"notebook kernel died: {e}")
    texts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            texts.append(out.get("text", ""))
    return "".join(texts)


def _sweep_rows():
    rows = []
    for ep in range(4):
        for i in range(2):
            for j in range(3):
                rows.append(
                    dict(
                        dataset="toy",
                        episode=ep,
                        step=0,
                        region=f"r{i}c{j}",
                        kind="object",
                        delta=0.001 * (1 + ep + 3 * i + j),
                        policy="analytic",
                        config_hash="h1",
                    )
                )
        rows.append(
            dict(
                dataset="toy",
                episode=ep,
                step=0,
                region="wall",
                kind="background",
                delta=0.0 if ep == 0 else 0.01 * ep,
                policy="analytic",
                config_hash="h1",
            )
        )
    return rows


@pytest.mark.slow
def test_notebook_runs_on_small_results(tmp_path, monkeypatch):
    sweep = tmp_path / "sweep.jsonl"
    ResultsFile(sweep).append(_sweep_rows())
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps([{"episode": e, "step": 0, "region": "r0c0"} for e in range(4)]))
    tau = tmp_path / "tau.json"
    run_calibration(str(sweep), str(tau), alpha=0.2, labels_path=str(labels))
    removal_rows = [
        dict(
            condition="objects",
            kind="object",
            tau=0.002,
            probe_delta=d,
            removal_delta=2 * d,
            probe_selected=d >= 0.002,
            removal_matters=2 * d >= 0.002,
            gradcam_selected=True,
        )
        for d in (0.0001, 0.0005, 0.003)
    ]
    bench = tmp_path / "bench.json"
    bench.write_text(
        json.dumps(
            {
                "results": [
                    {"method": "octo", "condition": "distractors", "successes": 3, "trials": 10},
                    {"method": "byovla", "condition": "distractors", "successes": 7, "trials": 10},
                    {"method": "byovla", "condition": "clean", "success": True},
                    {"method": "byovla", "condition": "clean", "success": False},
                ],
                "removal": {"rows": removal_rows, "summary": summarize(removal_rows)},
            }
        )
    )
    figures = tmp_path / "figs"
    text = _run(
        {
            "BYOVLA_SWEEP_RESULTS": str(sweep),
            "BYOVLA_TAU": str(tau),
            "BYOVLA_BENCHMARK": str(bench),
            "BYOVLA_FIGURES": str(figures),
        },
        monkeypatch,
    )
    assert "28 rows, 4 frames" in text
    # n = 4 labelled r0c0 Deltas, alpha = 0.2: k = ceil(5 * 0.8) = 4 -> the largest, 0.004
    assert re.search(r"conformal\s+object\s+tau = 0\.004\s+\(n = 4\)", text), text
    assert "| byovla | 0.50 (1/2) | 0.70 (7/10) |" in text
    assert "| octo | - | 0.30 (3/10) |" in text
    assert "| object | 3 | 1 | 1.00 | probe | 100% | 100% | 100% |" in text, text
    names = ("delta_distributions", "grid_heatmap", "frame_region_heatmap", "success_rates")
    for name in (*names, "delta_scatter"):
        assert (figures / f"{name}.png").stat().st_size > 1000


@pytest.mark.slow
def test_notebook_skips_missing_inputs_with_a_message(tmp_path, monkeypatch):
    text = _run(
        {
            "BYOVLA_SWEEP_RESULTS": str(tmp_path / "none.jsonl"),
            "BYOVLA_TAU": str(tmp_path / "none.json"),
            "BYOVLA_BENCHMARK": str(tmp_path / "none_bench.json"),
            "BYOVLA_FIGURES": str(tmp_path / "figs"),
        },
        monkeypatch,
    )
    assert "No sweep results at" in text
    assert "success-rate table skipped" in text
    assert "has no removal analysis" in text
    assert not list((tmp_path / "figs").iterdir())
