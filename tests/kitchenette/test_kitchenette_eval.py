"""The kitchenette evaluation: smoke run of every method, outputs, determinism, bad flags."""

import json
import os
import pathlib
import re
import subprocess
import sys

import jax
import ml_collections
import numpy as np
import pytest

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render
from byovla_jax.kitchenette import evaluation as evaluate
from byovla_jax.kitchenette import policy as sim_policy
from experiments.configs import kitchenette_eval as eval_configs

REPO = pathlib.Path(__file__).resolve().parents[2]


def test_wilson_interval_hand_checked():
    lo, hi = evaluate.wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = evaluate.wilson_interval(0, 50)
    assert lo == 0.0 and hi == pytest.approx(0.0713, abs=1e-4)
    with pytest.raises(ValueError, match="trials"):
        evaluate.wilson_interval(0, 0)


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("methods", "vla,telepathy", "unknown method 'telepathy'"),
        ("conditions", "nominal,fog", "unknown condition 'fog'"),
        ("methods", "", "no method"),
        ("trials", 0, "trials must be a positive int"),
        ("methods", "vla,vla", "repeated method"),
    ],
)
def test_bad_config_is_a_clear_error(field, value, match):
    c = eval_configs.get_config("smoke")
    c[field] = value
    with pytest.raises(ValueError, match=match):
        evaluate.validate(c)


def test_checkpoint_field_takes_relative_paths_and_names_itself(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    c = eval_configs.get_config("smoke")
    c.checkpoint = "checkpoints/kitchenette/"
    with pytest.raises(
        FileNotFoundError,
        match=rf"config.checkpoint: no kitchenette checkpoint: Octo checkpoint folder "
        rf"{tmp_path}/checkpoints/kitchenette \(given as 'checkpoints/kitchenette/'\) "
        "does not exist",
    ):
        evaluate.run(c, "out")
    from byovla_jax.factory import create_policy

    with pytest.raises(FileNotFoundError, match=r"Octo checkpoint folder .*octo-s"):
        create_policy("octo", "~/octo-s")
    shipped = sim_policy.SHIPPED_CHECKPOINT.resolve()
    relative = os.path.relpath(shipped, tmp_path)
    policy = create_policy("octo", relative, dataset=sim_policy.DATASET_NAME).policy
    assert policy.model.directory == shipped


@pytest.mark.slow
def test_cli_rejects_bad_flags(tmp_path):
    for flags, msg in [
        (["--methods=vla,nope"], "unknown method"),
        (["--conditions=sideways"], "unknown condition"),
        (["--trials=0"], "trials must be a positive int"),
        # Both override forms reach the nested localizer settings.
        (["--config.localizer.name=sam4"], "unknown localizer 'sam4'"),
        (['--config.localizer.options={"rows": 1}'], "unknown oracle option"),
        (["--config.localizer.name=grid"], "unknown option(s) 'dilate_px'"),
    ]:
        r = subprocess.run(
            [
                sys.executable,
                str(REPO / "experiments" / "kitchenette_eval.py"),
                f"--output_dir={tmp_path}",
                *flags,
            ],
            env={**os.environ, "PYTHONPATH": str(REPO)},  # this checkout, not an install
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=120,
        )
        assert r.returncode != 0 and msg in r.stderr, r.stderr[-2000:]


def test_every_localizer_is_built_by_name_from_its_options():
    from byovla_jax.benchmark.methods import localizer_spec
    from byovla_jax.benchmark.oracle import OracleLocalizer as FrameOracleLocalizer
    from byovla_jax.kitchenette import render, trials, truth
    from byovla_jax.kitchenette.oracle import OracleConfig, OracleLocalizer
    from byovla_jax.localize.base import FixedLocalizer

    c = eval_configs.get_config("smoke")
    c.seed = 3
    c.localizer.options.miss_prob = 0.25
    frame = truth.frame(trials.trial_state("evaluation", 0, 0, "objects"), render.DEFAULT_SIZE)
    for method, surfaces in (("byovla", ()), ("byovla_support_relevant", ("counter",))):
        loc = evaluate.episode_localizer(method, c)
        assert isinstance(loc, FrameOracleLocalizer) and loc.needs_frame_info
        loc.localize(frame, "x")  # the frame's oracle builds the kitchenette's localizer
        expected = OracleConfig(miss_prob=0.25, relevant_surfaces=surfaces)
        assert isinstance(loc._part, OracleLocalizer) and loc._part.config == expected
    options = localizer_spec("byovla_support_relevant", c).kwargs
    assert options["relevant_surfaces"] == ("counter",) and options["seed"] == 0
    assert options["miss_prob"] == 0.25
    c.localizer.options.seed = 7  # an option given is kept; the run's seed is another
    assert localizer_spec("byovla", c).kwargs["seed"] == 7 and c.seed == 3
    c.localizer = ml_collections.ConfigDict({"name": "fixed", "options": {"regions": []}})
    assert localizer_spec("byovla", c).kwargs == {"regions": ()}
    assert isinstance(evaluate.episode_localizer("byovla", c), FixedLocalizer)
    c.methods = "byovla"
    evaluate.validate(c)


@pytest.mark.parametrize(
    "localizer,match",
    [
        ("oracle", r"config.localizer must be \{name, options\}"),
        ({"name": "sam4", "options": {}}, "unknown localizer 'sam4'"),
        ({"name": "oracle", "options": [1]}, "options must be a mapping"),
    ],
)
def test_bad_localizer_settings_are_clear_errors(localizer, match):
    c = eval_configs.get_config("smoke")
    del c["localizer"]
    c.localizer = localizer
    with pytest.raises(ValueError, match=match):
        evaluate.validate(c)


@pytest.mark.slow
def test_replot_reads_results_saved_with_the_old_localizer_fields(tmp_path):
    import shutil

    saved = REPO / "experiments" / "results" / "kitchenette"
    copy = tmp_path / "copy"
    shutil.copytree(saved, copy)
    # The committed results, their config written in the shape of the runs before
    # localizers were {name, options} (the v2 table's results.json had exactly these keys).
    results = json.loads((copy / "results.json").read_text())
    options = results["config"].pop("localizer")["options"]
    results["config"].update(
        localizer="oracle",
        localizer_options="",
        oracle_dilate_px=options["dilate_px"],
        oracle_erode_px=options["erode_px"],
        oracle_miss_prob=options["miss_prob"],
    )
    (copy / "results.json").write_text(json.dumps(results))
    (copy / "results.md").unlink()
    table = evaluate.replot(copy)
    assert table in (copy / "results.md").read_text()
    assert (copy / "results.md").read_text() == (saved / "results.md").read_text()


@pytest.mark.slow
def test_shipped_checkpoint_loads_and_acts(shipped_policy):
    state = jax.jit(env.reset)(jax.random.key(0), env.make_scene(0))
    img = np.asarray(render.render(state))[None]
    a = np.asarray(shipped_policy.sample_actions(jax.random.key(1), img, cat.INSTRUCTIONS[0], 3))
    assert a.shape == (1, 3, 4, 7) and np.isfinite(a).all()
    # Un-normalised with its own statistics: translations within the diffusion head's clip
    # (5 standard deviations of the demos' centimetre steps), not raw normalised values.
    assert np.abs(a[..., :3]).max() < 0.05
    # At the start of an episode the fingers stay open (Bridge's >= 0.7), as in every demo.
    assert (a[..., 0, 6] >= 0.7).mean() >= 2 / 3


FIGURES = (
    "success_rates.png",
    "success_heatmap.png",
    "example_frames.png",
    "delta_scatter.png",
    "removal_sets_frames.png",
)


@pytest.fixture(scope="module")
def smoke_run(shipped_policy, tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    return out, evaluate.run(eval_configs.get_config("smoke"), out)


@pytest.mark.slow
def test_smoke_runs_every_method_and_writes_outputs(smoke_run):
    out, cells = smoke_run
    c = eval_configs.get_config("smoke")
    methods, conditions = evaluate.validate(c)
    assert set(methods) == set(evaluate.available_methods())
    assert {(x["method"], x["condition"]) for x in cells} == {
        (m, k) for m in methods for k in conditions
    }
    saved = json.loads((out / "results.json").read_text())
    assert saved["results"] == cells and saved["config"]["trials"] == c.trials
    for x in cells:
        assert x["trials"] == c.trials and 0 <= x["successes"] <= x["trials"]
        assert x["ci_low"] <= x["rate"] <= x["ci_high"]
        # Every method really ran: no episode silently fell back to unedited frames.
        assert x["fallback_episodes"] == 0, x
    table = (out / "results.md").read_text()
    assert all(evaluate.METHOD_LABELS[m] in table for m in methods)
    assert {"byovla_tau_cal", "byovla_support_relevant", "byovla_shade"} <= set(methods)
    for png in FIGURES:
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The example comes from a probed frame with per-region Deltas.
    assert saved["example_regions"] and all("delta" in r for r in saved["example_regions"])
    # The removal analysis: one row per distraction region of each trial's first frame ...
    rows = saved["removal"]["rows"]
    first = [r for r in rows if r["frame"] == "first" and r["kind"] != "object_set"]
    assert {r["condition"] for r in first} == {"objects", "background", "support"}
    assert {(r["condition"], r["trial"]) for r in first} == {
        (k, i) for k in ("objects", "background", "support") for i in range(c.trials)
    }
    for r in rows:
        assert r["removal_delta"] >= 0 and r["probe_delta"] >= 0
        assert r["removal_matters"] == (r["removal_delta"] >= r["tau"])
        # byovla_plus's probe scored on the same rows: its Delta, its selection
        assert r["plus_delta"] >= 0 and isinstance(r["plus_selected"], bool)
        if r["kind"] == "object":  # objects are blurred by both probes: the same Delta
            assert r["plus_delta"] == pytest.approx(r["probe_delta"], abs=1e-6)
        if r["kind"] == "background":
            assert r["plus_selected"] == (r["plus_delta"] >= r["tau"])
    assert "plus" in saved["removal"]["summary"]["all"]
    assert "plus_any_member" in saved["removal"]["summary"]["object_sets"]["first"]
    assert [r["kind"] for r in first if r["condition"] != "objects"] == ["background"] * 4
    assert saved["removal"]["summary"]["all"]["n"] == len(first)
    # ... one set of all object regions per objects frame, and the later frame (call 1).
    frames = {(r["trial"], r["call"]) for r in rows if r["condition"] == "objects"}
    for trial, call in frames:
        here = [
            r for r in rows if (r["condition"], r["trial"], r["call"]) == ("objects", trial, call)
        ]
        (s,) = [r for r in here if r["kind"] == "object_set"]
        assert sorted(s["members"]) == sorted(r["region"] for r in here if r["kind"] == "object")
    assert {r["call"] for r in rows if r["frame"] == "later"} == {1}
    assert saved["removal"]["summary"]["object_sets"]["first"]["n"] == c.trials
    assert "later_frames" in saved["removal"]["summary"]
    assert "Spearman" in table and "removal" in table


@pytest.mark.slow
def test_identical_seeds_identical_results(smoke_run, tmp_path):
    _, cells = smoke_run
    c = eval_configs.get_config("smoke")
    c.methods, c.conditions = "vla,byovla", "objects"
    again = evaluate.run(c, tmp_path)
    first = [x for x in cells if x["method"] in ("vla", "byovla") and x["condition"] == "objects"]
    assert again == first
    # Episode by episode: same outcome and the same final object position.
    eps_a = json.loads((smoke_run[0] / "results.json").read_text())["episodes"]
    eps_b = json.loads((tmp_path / "results.json").read_text())["episodes"]
    assert set(eps_b) == {"vla/objects", "byovla/objects"}
    for k, v in eps_b.items():
        assert v == eps_a[k] and len(v) == c.trials


@pytest.mark.slow
def test_chosen_trial_indices_reproduce_the_full_runs_episodes(shipped_policy):
    c = eval_configs.get_config("smoke")
    c.trials, c.max_steps = 4, 12
    _, _, full = evaluate.run_cell(shipped_policy, "vla", "objects", c)
    assert [e["trial"] for e in full] == [0, 1, 2, 3]
    c.trial_indices = "3,1"
    _, n, some = evaluate.run_cell(shipped_policy, "vla", "objects", c)
    assert n == 2
    assert some == [full[1], full[3]]


@pytest.mark.parametrize(
    "value,match", [("1,x", "comma-separated ints"), ("2,2", "distinct"), ("-1", "non-negative")]
)
def test_bad_trial_indices_are_a_clear_error(value, match):
    c = eval_configs.get_config("smoke")
    c.trial_indices = value
    with pytest.raises(ValueError, match=match):
        evaluate.validate(c)
    c.trial_indices, c.split = "", "training"
    with pytest.raises(ValueError, match="unknown split"):
        evaluate.validate(c)


@pytest.mark.slow
def test_results_record_paired_tests_and_provenance(smoke_run):
    out, _ = smoke_run
    saved = json.loads((out / "results.json").read_text())
    tests = {(t["a"], t["b"]): t for t in saved["paired_tests"]}
    assert ("byovla/objects", "vla/objects") in tests
    assert ("vla/nominal", "vla/support") in tests
    for variant in ("byovla_tau_cal", "byovla_support_relevant", "byovla_shade"):
        assert (f"{variant}/background", "byovla/background") in tests
        assert (f"{variant}/support", "vla/support") in tests
    for t in tests.values():
        assert t["pairs"] == saved["config"]["trials"] and 0 <= t["p_value"] <= 1
    assert len(saved["checkpoint_sha256"]) == 64
    assert "exact McNemar p" in (out / "results.md").read_text()


@pytest.mark.slow
def test_replot_redraws_from_saved_results(smoke_run, tmp_path):
    import shutil

    out, _ = smoke_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    for f in ("results.md", *FIGURES):
        (copy / f).unlink()
    table = evaluate.replot(copy)
    assert table in (copy / "results.md").read_text()
    assert (copy / "results.md").read_text() == (out / "results.md").read_text()
    for png in FIGURES:
        assert (copy / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(FileNotFoundError, match="no results.json"):
        evaluate.replot(tmp_path / "empty")


@pytest.mark.slow
def test_readme_block_is_generated_from_results(smoke_run, tmp_path):
    from byovla_jax.benchmark import report

    out, _ = smoke_run
    saved = json.loads((out / "results.json").read_text())
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{report.README_START}\nold\n{report.README_END}\n\ntail\n")
    report.update_readme(readme, saved)
    text = readme.read_text()
    assert "old" not in text and text.startswith("# title") and text.endswith("tail\n")
    assert "exact McNemar p" in text and "Octo (raw)" in text
    # one table: the paired tests stay in results.md, which the block links
    assert "| comparison |" not in text and "(experiments/results/kitchenette/results.md)" in text
    readme.write_text("no markers")
    with pytest.raises(ValueError, match="markers"):
        report.update_readme(readme, saved)


@pytest.mark.slow
def test_a_stopped_run_resumes_from_its_saved_cells(smoke_run, tmp_path):
    out, cells = smoke_run
    saved = json.loads((out / "cells" / "vla__objects.json").read_text())
    assert saved["row"] in cells  # every finished cell was saved as it finished
    saved["row"]["note"] = "from the saved cell"  # so a reused cell can be told apart
    (tmp_path / "cells").mkdir()
    (tmp_path / "cells" / "vla__objects.json").write_text(json.dumps(saved))
    c = eval_configs.get_config("smoke")
    c.methods, c.conditions, c.resume = "vla,byovla", "objects", True
    again = evaluate.run(c, tmp_path)
    assert again[0]["note"] == "from the saved cell"  # reused, not run again
    assert again[1] in cells  # the missing cell ran, with the same episodes as in one go
    assert (tmp_path / "cells" / "byovla__objects.json").is_file()
    c.max_steps += 1  # other settings: the saved cells are not this run's
    with pytest.raises(ValueError, match="vla__objects.json was saved by a run with other"):
        evaluate.run(c, tmp_path)


@pytest.mark.slow
def test_the_resume_flag_reuses_the_saved_cells(tmp_path):
    flags = [
        "--smoke",
        "--methods=vla",
        "--conditions=nominal",
        "--config.removal_analysis=False",
        "--compilation_cache=",
        f"--output_dir={tmp_path}",
    ]

    def run(*extra):
        done = subprocess.run(
            [sys.executable, str(REPO / "experiments/kitchenette_eval.py"), *flags, *extra],
            env={**os.environ, "PYTHONPATH": str(REPO)},  # this checkout, not an install
            capture_output=True,
            text=True,
            timeout=600,
            cwd=REPO,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout

    first = run()
    assert "resumed" not in first and (tmp_path / "cells" / "vla__nominal.json").is_file()
    # The job ends with its count of compiled programs, their seconds and the costliest.
    count = re.search(r"^(\d+) programs compiled, (\d+) s backend compile \(", first, re.M)
    assert count and int(count[1]) > 0, first[-2000:]
    assert re.search(r"^ +\d+ programs +[\d.]+ s  jit\(", first, re.M), first[-2000:]
    again = run("--resume")
    assert "resumed 1 saved cells of 1" in again
    table = [line for line in first.splitlines() if line.startswith("| Octo (raw)")]
    assert table and table == [x for x in again.splitlines() if x.startswith("| Octo (raw)")]
