"""Octo checkpoints by path as users type them: relative, ``~``, ``Path``, trailing slashes;
and one clear error per wrong target.

Parameters are compared between spellings of one folder, never against stored numbers
(the shipped kitchenette checkpoint may be retrained).
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil

import numpy as np
import pytest

from byovla_jax import paths
from byovla_jax.factory import create_policy
from byovla_jax.kitchenette.training import SHIPPED_CHECKPOINT
from byovla_jax.models.octo import load_octo, save_octo
from byovla_jax.models.octo.checkpoint import flatten
from byovla_jax.policies.octo import OctoPolicy

REPO = pathlib.Path(__file__).resolve().parents[3]


def _same_params(a, b):
    fa, fb = flatten(a.params), flatten(b.params)
    assert fa.keys() == fb.keys()
    for k in fa:
        assert fa[k].dtype == fb[k].dtype and np.array_equal(fa[k], fb[k]), k


def _spellings(folder: pathlib.Path, monkeypatch, elsewhere: pathlib.Path):
    """(label, thunk) pairs: each loads ``folder`` spelled another way."""
    home = folder.parent

    def relative_from(cwd):
        def load():
            monkeypatch.chdir(cwd)
            return load_octo(os.path.relpath(folder, cwd) + "/")

        return load

    def tilde():
        monkeypatch.setenv("HOME", str(home))
        return load_octo(f"~/{folder.name}")

    return [
        ("relative", relative_from(folder.parent.parent)),
        ("relative from another directory", relative_from(elsewhere)),
        ("~", tilde),
        ("Path", lambda: load_octo(pathlib.Path(folder))),
    ]


@pytest.fixture(scope="module")
def tiny_dir(tiny_model, tmp_path_factory):
    return save_octo(tiny_model, tmp_path_factory.mktemp("octo") / "tiny", step=3)


@pytest.mark.slow
def test_shipped_kitchenette_by_every_spelling(monkeypatch, tmp_path):
    folder = SHIPPED_CHECKPOINT.resolve()
    ref = load_octo(str(folder))
    assert ref.directory == folder
    for label, load in _spellings(folder, monkeypatch, tmp_path):
        model = load()
        assert model.directory == folder, label
        _same_params(ref, model)
    # As the docs write it: the relative path, from the repository root.
    monkeypatch.chdir(REPO)
    _same_params(ref, load_octo("byovla_jax/kitchenette/assets/kitchenette_octo"))


@pytest.mark.slow
def test_saved_checkpoint_by_every_spelling(tiny_dir, monkeypatch, tmp_path):
    ref = load_octo(tiny_dir)
    for label, load in _spellings(tiny_dir, monkeypatch, tmp_path):
        model = load()
        assert model.directory == tiny_dir, label
        _same_params(ref, model)


def test_fixture_checkpoint_by_relative_path(octo_fixture_dir, monkeypatch, tmp_path):
    """The released-layout fixture in tests/fixtures (aggregated msgpack)."""
    ref = load_octo(octo_fixture_dir / "tiny_checkpoint")
    monkeypatch.chdir(tmp_path)
    rel = os.path.relpath(octo_fixture_dir / "tiny_checkpoint", tmp_path)
    _same_params(ref, load_octo(rel + "/"))


def test_save_to_a_relative_path_round_trips(tiny_model, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    d = save_octo(tiny_model, "runs/ckpt/", step=5)
    assert d == tmp_path / "runs" / "ckpt" and (d / "5" / "default").is_dir()
    monkeypatch.setenv("HOME", str(tmp_path / "runs"))
    e = tiny_model.save("~/other")
    assert e == tmp_path / "runs" / "other"
    monkeypatch.chdir(tmp_path / "runs")
    _same_params(tiny_model, load_octo("ckpt"))
    _same_params(tiny_model, load_octo("other", step=0))
    with pytest.raises(paths.NotAFolderError, match=r"cannot save .*config.json: it is a file"):
        save_octo(tiny_model, "ckpt/config.json")


def test_the_octo_factory_takes_a_relative_path(tiny_dir, monkeypatch, word_tokenizer):
    monkeypatch.chdir(tiny_dir.parent)
    trained = create_policy("octo", "tiny/", tokenizer=word_tokenizer, dataset="bridge_dataset")
    assert isinstance(trained.policy, OctoPolicy) and trained.policy.model.directory == tiny_dir
    assert trained.metadata == {"checkpoint": "tiny/", "dataset": "bridge_dataset"}
    with pytest.raises(ValueError, match="must be a loaded OctoModel.*create_policy"):
        OctoPolicy("tiny/", tokenizer=word_tokenizer)  # the adapter loads nothing itself


# ---------------------------------------------------------------------------------------
# Wrong targets: one error each, naming the path and what was expected


def test_missing_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(
        FileNotFoundError,
        match=re.escape(f"Octo checkpoint folder {tmp_path / 'checkpoints' / 'octo'} ")
        + r"\(given as 'checkpoints/octo'\) does not exist.*write hf://checkpoints/octo",
    ):
        load_octo("checkpoints/octo")


def test_a_file_instead_of_the_folder(tiny_dir):
    with pytest.raises(
        NotADirectoryError,
        match=rf"config.json is a file, expected a folder; did you mean its folder "
        rf"{re.escape(str(tiny_dir))}\?",
    ):
        load_octo(tiny_dir / "config.json")


@pytest.mark.parametrize("below", ["3", "3/default", "3/default/"])
def test_a_step_folder_instead_of_the_checkpoint(tiny_dir, below):
    with pytest.raises(
        paths.StepFoldersError,
        match=rf"step-3 parameter folder of the Octo checkpoint {re.escape(str(tiny_dir))}, "
        rf"not the checkpoint folder: pass load_octo\('{re.escape(str(tiny_dir))}', step=3\)",
    ):
        load_octo(f"{tiny_dir}/{below}")


def test_a_parent_of_several_step_checkpoints(tiny_dir, tmp_path):
    for step in (1000, 500):
        shutil.copytree(tiny_dir, tmp_path / "run" / str(step))
    with pytest.raises(
        ValueError,
        match=r"run is not an Octo checkpoint folder but holds 2 of them, one per step "
        rf"\(500, 1000\): pass one step's folder, e\.g\. "
        rf"load_octo\('{re.escape(str(tmp_path / 'run' / '1000'))}'\)",
    ):
        load_octo(tmp_path / "run")
    _same_params(load_octo(tiny_dir), load_octo(tmp_path / "run" / "1000"))


def test_a_training_state_folder(tiny_dir, tmp_path):
    for step in (2, 4):
        shutil.copytree(tiny_dir / "3", tmp_path / "state" / str(step))
    with pytest.raises(
        paths.StepFoldersError,
        match=r"state holds step folders 2, 4 but no config.json.*training state.*"
        r"load_octo\(path, step=N\)",
    ):
        load_octo(tmp_path / "state")


def test_several_steps_in_one_checkpoint_pick_with_step(tiny_model, tiny_dir, tmp_path):
    d = shutil.copytree(tiny_dir, tmp_path / "ckpt")
    shutil.copytree(d / "3", d / "9")
    assert load_octo(d).directory == d  # the largest step, as Octo's loader
    _same_params(load_octo(d, step=3), tiny_model)
    with pytest.raises(
        FileNotFoundError,
        match=rf"no parameter folder .*ckpt.4.default \(steps present: \[3, 9\]\); "
        rf"pick one with load_octo\('{re.escape(str(d))}', step=N\)",
    ):
        load_octo(d, step=4)


def test_a_folder_that_is_not_an_octo_checkpoint(tiny_dir, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(
        FileNotFoundError,
        match=r"empty is not an Octo checkpoint folder: it has no config.json, "
        r"dataset_statistics.json, example_batch.msgpack \(expected config.json, "
        r"dataset_statistics.json, example_batch.msgpack\)",
    ):
        load_octo(tmp_path / "empty")
    d = shutil.copytree(tiny_dir, tmp_path / "other")
    (d / "config.json").write_text(json.dumps({"dataset_kwargs": {}}))
    with pytest.raises(
        paths.WrongFolderError, match=r"other.config.json is not an Octo checkpoint config"
    ):
        load_octo(d)
    d = shutil.copytree(tiny_dir, tmp_path / "nosteps")
    shutil.rmtree(d / "3")
    with pytest.raises(
        paths.WrongFolderError,
        match=r"no <step>/default parameter folder in the Octo checkpoint folder .*nosteps",
    ):
        load_octo(d)


@pytest.mark.parametrize(
    ("name", "what"),
    [
        ("config.json", "JSON checkpoint config"),
        ("dataset_statistics.json", "JSON dataset statistics"),
        ("example_batch.msgpack", "msgpack example batch"),
    ],
)
def test_an_unreadable_file(tiny_dir, tmp_path, name, what):
    d = shutil.copytree(tiny_dir, tmp_path / "broken")
    (d / name).write_bytes(b"\xc1 not a " + name.encode())
    with pytest.raises(
        paths.UnreadableError,
        match=rf"cannot read the {what} {re.escape(str(d / name))}: not valid",
    ):
        load_octo(d)


def test_unreadable_parameters(tiny_dir, tmp_path):
    d = shutil.copytree(tiny_dir, tmp_path / "broken")
    for f in (d / "3" / "default").rglob("*"):
        if f.is_file() and f.name != "_CHECKPOINT_METADATA":
            f.write_bytes(b"garbage")
    with pytest.raises(
        paths.UnreadableError, match=rf"cannot read the orbax parameters in {re.escape(str(d))}"
    ):
        load_octo(d)


def test_hub_names_keep_working_as_before():
    with pytest.raises(FileNotFoundError, match="local folder"):  # HF_HUB_OFFLINE=1 in tests
        load_octo("hf://rail-berkeley/octo-small-1.5/")
    with pytest.raises(ValueError, match="step cannot be given"):
        load_octo("hf://rail-berkeley/octo-small-1.5", step=1)
