"""The kitchenette policy and its training script take paths as users type them."""

from __future__ import annotations

import os
import re

import pytest
from absl import app

from byovla_jax import paths
from byovla_jax.kitchenette import policy, training
from experiments import train_kitchenette_policy as script


def test_load_policy_by_relative_path(monkeypatch, tmp_path):
    folder = policy.SHIPPED_CHECKPOINT.resolve()
    monkeypatch.chdir(tmp_path)
    model = policy.load_model(os.path.relpath(folder, tmp_path) + "/")
    assert model.directory == folder


def test_wrong_checkpoint_targets_say_what_was_expected(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(NotADirectoryError, match=r"notes.txt is a file, expected a folder"):
        policy.load_model(tmp_path / "notes.txt")
    with pytest.raises(
        paths.WrongFolderError,
        match=rf"no kitchenette checkpoint: {re.escape(str(tmp_path))} is not an Octo "
        r"checkpoint folder: it has no config.json.*train_kitchenette_policy",
    ):
        policy.load_model(tmp_path)


def test_milestones_of_a_missing_workdir(tmp_path):
    with pytest.raises(paths.MissingPathError, match=r"training workdir .*run does not exist"):
        training.milestone_params(tmp_path / "run", None, 2)


def test_script_paths_resolve_once(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    out, work = script.check_paths("ckpt/", "~/runs/kitchenette", False, False)
    assert out == tmp_path / "ckpt" and work == tmp_path / "runs" / "kitchenette"
    assert script.check_paths("ckpt", None, False, False)[1] is None


def test_script_paths_wrong_targets(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("x")
    (tmp_path / "ckpt").mkdir()
    with pytest.raises(app.UsageError, match=r"--output_dir .*file is a file, expected"):
        script.check_paths("file", None, True, False)
    with pytest.raises(app.UsageError, match=r"--output_dir .*ckpt exists; pass --overwrite"):
        script.check_paths("ckpt", None, False, False)
    with pytest.raises(app.UsageError, match=r"--workdir .*file is a file, expected a folder"):
        script.check_paths("new", "file", False, False)
    with pytest.raises(app.UsageError, match=r"--resume needs --workdir"):
        script.check_paths("new", None, False, True)
    with pytest.raises(
        app.UsageError,
        match=rf"--resume: no saved training state in {re.escape(str(tmp_path / 'run'))}/state",
    ):
        script.check_paths("new", "run", False, True)
    (tmp_path / "run" / "state" / "4").mkdir(parents=True)
    assert script.check_paths("new", "run/", False, True)[1] == tmp_path / "run"
