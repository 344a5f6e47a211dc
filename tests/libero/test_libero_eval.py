"""The LIBERO benchmark's command line: the smoke, and its clear errors (needs the ``libero``
extra; the smoke runs screening-split trials only).

The smoke runs every method of the frozen protocol in every condition (two 8-step
screening episodes per cell), then the removal analysis; the CI runs it.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from tests.libero.conftest import needs_libero

pytestmark = [needs_libero]

SCRIPT = "experiments/libero_eval.py"


def _run(*flags: str, timeout: int = 900) -> subprocess.CompletedProcess:
    root = pathlib.Path(__file__).resolve().parents[2]
    return subprocess.run(
        [sys.executable, str(root / SCRIPT), *flags],
        env={**os.environ, "PYTHONPATH": str(root)},  # this checkout, not an install
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=root,
    )


@pytest.mark.slow
def test_the_smoke_runs_every_method_and_condition_and_writes_its_outputs(tmp_path):
    from byovla_jax.libero import protocol

    out = tmp_path / "smoke"
    done = _run("--smoke", "--compilation_cache=", f"--output_dir={out}")
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    cells = {(c["method"], c["condition"]) for c in results["results"]}
    methods = (*protocol.METHODS, *protocol.VARIANTS)
    assert cells == {(m, c) for m in methods for c in protocol.CONDITIONS}
    for eps in results["episodes"].values():  # two trials, tasks 0 and 1, screening state 5
        assert [(e["trial"], e["task"], e["init_state"]) for e in eps] == [(0, 0, 5), (1, 1, 5)]
        assert all(e["steps"] == 8 for e in eps if not e["success"])  # the smoke's 8 steps
    with_mug = results["episodes"]["vla/with_mug"]
    assert {e["suite"] for e in with_mug} == {"libero_object_with_mug"}
    assert [e["suite_task"] for e in with_mug] == [0, 4]  # its own order of the tasks
    rows = results["removal"]["rows"]
    assert {r["condition"] for r in rows} == set(protocol.CONDITIONS) - {"nominal"}
    assert any("mug" in r["region"] for r in rows if r["condition"] == "with_mug")
    assert any(r["region"] == "floor" for r in rows if r["condition"] == "floor")
    assert all(r["removal_delta"] >= 0 for r in rows)
    for cell, eps in results["episodes"].items():  # no BYOVLA stage fell back to the raw frame
        assert all(e.get("fallback_frames", 0) == 0 for e in eps), (cell, eps)
    for name in ("results.md", "success_rates.png", "example_frames.png", "cells/vla__floor.json"):
        assert (out / name).stat().st_size > 0


def test_bad_flags_get_one_clear_line(tmp_path):
    done = _run("--smoke", "--conditions=with_milk", f"--output_dir={tmp_path}", timeout=300)
    assert done.returncode != 0
    assert "unknown condition 'with_milk'; known: nominal, with_mug, with_yellow_book, floor" in (
        done.stderr
    )
    done = _run("--split=screening", "--trial_indices=100", "--methods=vla", timeout=300)
    assert done.returncode != 0 and "the screening split has trials 0..99" in done.stderr
