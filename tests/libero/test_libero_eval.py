"""The LIBERO benchmark's command line: the smoke of every method on two conditions, and its
clear errors (needs the ``libero`` extra; the smoke runs screening-split trials only)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.libero.conftest import needs_libero

pytestmark = [needs_libero]

SCRIPT = "experiments/libero_eval.py"


def _run(*flags: str, timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, SCRIPT, *flags], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_the_smoke_runs_every_method_and_writes_its_outputs(tmp_path):
    out = tmp_path / "smoke"
    done = _run("--smoke", "--conditions=nominal,with_mug", f"--output_dir={out}")
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    from byovla_jax.libero.evaluation import available_methods

    assert results["methods"] == list(available_methods())
    cells = {(c["method"], c["condition"]) for c in results["results"]}
    assert cells == {(m, c) for m in results["methods"] for c in ("nominal", "with_mug")}
    for eps in results["episodes"].values():  # two trials, tasks 0 and 1, screening state 5
        assert [(e["trial"], e["task"], e["init_state"]) for e in eps] == [(0, 0, 5), (1, 1, 5)]
    with_mug = results["episodes"]["vla/with_mug"]
    assert {e["suite"] for e in with_mug} == {"libero_object_with_mug"}
    rows = results["removal"]["rows"]
    assert rows and {r["condition"] for r in rows} == {"with_mug"}
    assert any("mug" in r["region"] for r in rows)
    for name in ("results.md", "success_rates.png", "example_frames.png"):
        assert (out / name).stat().st_size > 0


def test_bad_flags_get_one_clear_line(tmp_path):
    done = _run("--smoke", "--conditions=with_milk", f"--output_dir={tmp_path}", timeout=300)
    assert done.returncode != 0
    assert "unknown condition 'with_milk'; known: nominal, with_mug, with_yellow_book, floor" in (
        done.stderr
    )
    done = _run("--split=screening", "--trial_indices=100", "--methods=vla", timeout=300)
    assert done.returncode != 0 and "the screening split has trials 0..99" in done.stderr
