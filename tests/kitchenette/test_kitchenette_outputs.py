"""The main job's output folders: ``--smoke`` writes its own folder, never the main results."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

from byovla_jax.kitchenette import evaluation as evaluate

REPO = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = REPO / "experiments" / "kitchenette_eval.py"

# The script as a user runs it, with the benchmark replaced by a stub that writes results.md
# (the folder choice and the flags are real; the episodes are not what is tested here).
_STUB = """
import pathlib, runpy, sys
from byovla_jax.kitchenette import evaluation as ke

def fake_run(config, output_dir):
    d = pathlib.Path(output_dir)
    d.mkdir(parents=True, exist_ok=True)
    (d / "results.md").write_text(f"stub trials={{config.trials}}\\n")

ke.run = fake_run
sys.argv[0] = {script!r}
runpy.run_path({script!r}, run_name="__main__")
"""


def _run(cwd, *flags):
    return subprocess.run(
        [sys.executable, "-c", _STUB.format(script=str(SCRIPT)), *flags],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_output_folder_choice():
    assert evaluate.choose_output_dir(None, smoke=False) == pathlib.Path("outputs/kitchenette")
    assert evaluate.choose_output_dir(None, smoke=True) == pathlib.Path("outputs/kitchenette_smoke")
    assert evaluate.choose_output_dir("elsewhere", smoke=True) == pathlib.Path("elsewhere")
    with pytest.raises(ValueError, match="would overwrite the main results"):
        evaluate.choose_output_dir("outputs/kitchenette/", smoke=True)


@pytest.mark.slow
def test_smoke_leaves_existing_main_results_untouched(tmp_path):
    main = tmp_path / "outputs" / "kitchenette"
    main.mkdir(parents=True)
    files = {"results.md": "main table\n", "results.json": "{}\n", "success_rates.png": "png"}
    for name, text in files.items():
        (main / name).write_text(text)
    stamps = {p.name: p.stat().st_mtime_ns for p in main.iterdir()}

    r = _run(tmp_path, "--smoke")
    assert r.returncode == 0, r.stderr[-2000:]
    smoke = (tmp_path / "outputs" / "kitchenette_smoke" / "results.md").read_text()
    assert smoke.startswith("stub trials=")
    # The explicit main folder with --smoke is refused, in one line plus the --help pointer.
    r = _run(tmp_path, "--smoke", "--output_dir=outputs/kitchenette")
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert "would overwrite the main results" in lines[0] and "--help" in lines[-1]
    assert len(lines) == 2, r.stderr[-2000:]

    assert {p.name: p.read_text() for p in main.iterdir()} == files
    assert {p.name: p.stat().st_mtime_ns for p in main.iterdir()} == stamps


def test_help_exits_zero():
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--help"],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "kitchenette_smoke" in r.stdout and "--output_dir" in r.stdout
