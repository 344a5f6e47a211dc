"""tau calibration: the paper's third quartile and split-conformal, by hand and empirically."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from byovla_jax.sweep.calibrate import (
    calibrate,
    conformal_rank,
    conformal_tau,
    quartile_tau,
    run_calibration,
)
from byovla_jax.sweep.results import ResultsFile, read_results, row_key

REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


def _calibrate_script(results, output_dir, *flags) -> subprocess.CompletedProcess:
    """``experiments/calibrate_threshold.py --results=... --output_dir=...`` as a user runs it."""
    return subprocess.run(
        [sys.executable, str(REPO / "experiments" / "calibrate_threshold.py"),
         f"--results={results}", *flags, f"--output_dir={output_dir}"],
        capture_output=True, text=True, timeout=60, cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip


def test_quartile_by_hand():
    assert quartile_tau([1, 2, 3, 4, 5])["tau"] == 4.0
    # position 0.75 * 3 = 2.25 between the 3rd and 4th values: 3 + 0.25 * (4 - 3)
    assert quartile_tau([4, 1, 3, 2])["tau"] == pytest.approx(3.25)
    assert quartile_tau([1.0, None, float("nan"), 3.0]) == {"tau": 2.5, "n": 2, "q": 0.75}
    assert quartile_tau([])["tau"] is None


def test_conformal_on_a_hand_made_sample():
    sample = [0.5, 0.1, 0.9, 0.3, 0.7, 0.2, 0.8, 0.4, 0.6]  # n = 9
    # alpha = 0.2: k = ceil(10 * 0.8) = 8 -> the 8th smallest is 0.8
    r = conformal_tau(sample, alpha=0.2)
    assert (r["n"], r["k"], r["quantile"]) == (9, 8, 0.8)
    assert r["tau"] == np.nextafter(0.8, math.inf) and r["tau"] > 0.8
    assert r["calibration_flag_rate"] == pytest.approx(1 / 9)  # only 0.9 is above
    # alpha = 0.1: k = ceil(10 * 0.9) = 9 -> the largest, 0.9
    assert conformal_tau(sample, alpha=0.1)["quantile"] == 0.9
    # alpha = 0.05 needs k = ceil(9.5) = 10 > n: never flag, and say so
    r = conformal_tau(sample, alpha=0.05)
    assert r["k"] == 10 and r["tau"] == math.inf and "too few" in r["note"]


def test_conformal_rank_exact_products():
    assert conformal_rank(19, 0.05) == 19  # 20 * 0.95 is 19, not 20
    assert conformal_rank(9, 0.1) == 9
    assert conformal_rank(99, 0.1) == 90
    with pytest.raises(ValueError, match="alpha"):
        conformal_rank(10, 1.0)


def test_ties_at_zero_are_not_flagged():
    r = conformal_tau([0.0] * 10, alpha=0.1)
    assert r["quantile"] == 0.0 and r["tau"] > 0.0 and r["calibration_flag_rate"] == 0.0


def test_conformal_coverage_holds_empirically():
    """Over many seeded calibration draws, the chance a fresh innocuous Delta is flagged
    is at most alpha (and close to it: 1 - k/(n+1))."""
    rng = np.random.default_rng(0)
    n, alpha, trials, fresh = 40, 0.1, 2000, 200
    k = conformal_rank(n, alpha)
    cal = np.sort(rng.lognormal(-6.0, 1.0, size=(trials, n)), axis=1)
    tau = np.nextafter(cal[:, k - 1], np.inf)  # what conformal_tau returns, for all trials
    assert conformal_tau(cal[0], alpha)["tau"] == tau[0]
    test = rng.lognormal(-6.0, 1.0, size=(trials, fresh))
    rate = float(np.mean(test >= tau[:, None]))
    assert rate <= alpha + 0.005
    assert rate >= 1 - k / (n + 1) - 0.005  # not vacuous either


def _rows(n_obj=8, n_bg=5, policy="analytic", cfg="abc"):
    """n_obj "cup" objects with Delta 1, 2, ... mm and n_bg "wall" backgrounds at 1, 2, ... cm."""
    spec = [("cup", "object", 0.001 * (i + 1), i) for i in range(n_obj)]
    spec += [("wall", "background", 0.01 * (i + 1), i) for i in range(n_bg)]
    return [
        dict(
            dataset="d",
            episode=ep,
            step=0,
            region=region,
            kind=kind,
            delta=delta,
            policy=policy,
            config_hash=cfg,
        )
        for region, kind, delta, ep in spec
    ]


def test_calibrate_groups_by_kind_and_needs_labels():
    rows = _rows()
    out = calibrate(rows)
    assert out["quartile"]["object"] == quartile_tau([r["delta"] for r in rows[:8]])
    assert out["quartile"]["background"]["n"] == 5 and out["quartile"]["all"]["n"] == 13
    assert out["conformal"] is None and "no innocuous labels" in out["conformal_note"]
    for r in rows[:6]:
        r["innocuous"] = True
    out = calibrate(rows, alpha=0.3)
    # n = 6 labelled objects, k = ceil(7 * 0.7) = 5 -> the 5th smallest, 0.005
    assert out["conformal"]["object"]["quantile"] == pytest.approx(0.005)
    assert out["conformal"]["all"]["n"] == 6 and "background" not in out["conformal"]


def test_run_calibration_with_label_file_and_cli(tmp_path):
    res = tmp_path / "sweep.jsonl"
    ResultsFile(res).append(_rows())
    labels = tmp_path / "labels.jsonl"
    labels.write_text(
        "".join(json.dumps({"episode": i, "step": 0, "region": "cup"}) + "\n" for i in range(6))
    )
    out = tmp_path / "tau.json"
    report = run_calibration(str(res), str(out), alpha=0.05, labels_path=str(labels))
    assert report["conformal"]["object"]["n"] == 6
    saved = json.loads(out.read_text())  # strict JSON: never-flag written as null
    assert (
        saved["conformal"]["object"]["tau"] is None
        and "too few" in saved["conformal"]["object"]["note"]
    )
    assert saved["quartile"]["all"]["n"] == 13 and saved["policy"] == "analytic"

    ResultsFile(res).append(_rows(policy="octo", cfg="def"))
    with pytest.raises(ValueError, match="several"):
        run_calibration(str(res))
    out2 = tmp_path / "octo" / "tau.json"
    proc = _calibrate_script(res, out2.parent, "--policy=octo")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out2.read_text())["policy"] == "octo"


def test_calibration_reads_per_process_files_from_a_folder_or_a_glob(tmp_path):
    rows = _rows()
    one = tmp_path / "one" / "sweep.jsonl"
    ResultsFile(one).append(rows)
    multi = tmp_path / "multi"
    for i in range(2):  # as a 2-process sweep writes them: process i has episodes i, i + 2
        ResultsFile(multi / f"sweep.jsonl.p{i}-of-2").append(
            [r for r in rows if r["episode"] % 2 == i]
        )
    (multi / "tau.json").write_text("{}")  # other files in the folder are not read
    expected = run_calibration(str(one))
    for spec in (multi, multi / "sweep.jsonl.p*-of-2"):
        files, read = read_results(spec)
        names = [os.path.basename(f) for f in files]
        assert names == ["sweep.jsonl.p0-of-2", "sweep.jsonl.p1-of-2"]
        assert sorted(map(row_key, read)) == sorted(map(row_key, rows))
        proc = _calibrate_script(spec, tmp_path / "out")
        assert proc.returncode == 0, proc.stderr
        saved = json.loads((tmp_path / "out" / "tau.json").read_text())
        assert saved["num_rows"] == len(rows) and len(saved["results_files"]) == 2
        assert saved["quartile"] == expected["quartile"]  # the same rows, in another order


def test_reading_results_refuses_incomplete_or_overlapping_sweeps(tmp_path):
    rows = _rows()
    ResultsFile(tmp_path / "sweep.jsonl.p0-of-3").append(rows[:3])
    ResultsFile(tmp_path / "sweep.jsonl.p2-of-3").append(rows[3:])
    with pytest.raises(ValueError, match=r"processes \[1\] of 3 are missing"):
        read_results(tmp_path)
    ResultsFile(tmp_path / "sweep.jsonl.p1-of-3").append(rows[:1])
    with pytest.raises(ValueError, match="is in both .*p0-of-3 and .*p1-of-3"):
        read_results(tmp_path)
    with pytest.raises(FileNotFoundError, match="no sweep results at"):
        read_results(tmp_path / "nothing*.jsonl")
    with pytest.raises(FileNotFoundError, match="no sweep results at"):
        run_calibration(str(tmp_path / "missing.jsonl"))
