"""``byovla_jax.paths``: paths as users type them, and the errors for wrong targets."""

from __future__ import annotations

import os
import pathlib
import re

import pytest

from byovla_jax import paths


@pytest.fixture
def tree(tmp_path, monkeypatch):
    """tmp/ckpt/{config.json, weights.bin}, tmp/file.txt; the CWD is tmp, HOME is tmp/home."""
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "config.json").write_text("{}")
    (tmp_path / "ckpt" / "weights.bin").write_bytes(b"\0")
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "home").mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    return tmp_path


def test_spellings_resolve_to_one_absolute_path(tree):
    want = tree / "ckpt"
    for spelling in (
        "ckpt",
        "ckpt/",
        "./ckpt//",
        "home/../ckpt",
        "~/../ckpt",
        pathlib.Path("ckpt"),
        str(want),
        os.fsencode("ckpt"),
    ):
        got = paths.local_path(spelling)
        assert got == want and got.is_absolute(), spelling
    assert paths.checked_folder("~/../ckpt/", "model folder", ("config.json",)) == want


def test_relative_paths_follow_the_current_directory(tree, monkeypatch):
    monkeypatch.chdir(tree / "home")
    assert paths.local_path("../ckpt") == tree / "ckpt"
    with pytest.raises(paths.MissingPathError, match=re.escape(str(tree / "home" / "ckpt"))):
        paths.checked_folder("ckpt", "model folder")


def test_empty_and_non_path_arguments(tree):
    with pytest.raises(ValueError, match="empty path"):
        paths.local_path("")
    with pytest.raises(TypeError, match="str or os.PathLike"):
        paths.local_path(3)


def test_missing_folder_names_the_path_as_given_and_resolved(tree):
    with pytest.raises(FileNotFoundError) as e:
        paths.checked_folder("runs/ckpt", "Octo checkpoint folder", hint="Train one first")
    msg = str(e.value)
    assert isinstance(e.value, paths.PathError)
    assert f"Octo checkpoint folder {tree / 'runs' / 'ckpt'} (given as 'runs/ckpt')" in msg
    assert "does not exist" in msg and f"nearest existing folder is {tree}" in msg
    assert msg.endswith("Train one first")


def test_a_file_where_a_folder_was_expected(tree):
    with pytest.raises(NotADirectoryError, match=r"file.txt.* is a file, expected a folder$"):
        paths.checked_folder("file.txt", "model folder")
    # Pointing at the config file itself: the message suggests its folder.
    with pytest.raises(
        paths.NotAFolderError, match=rf"did you mean its folder {re.escape(str(tree / 'ckpt'))}"
    ):
        paths.checked_folder("ckpt/config.json", "model folder", ("config.json",))


def test_a_folder_of_another_kind(tree):
    with pytest.raises(
        FileNotFoundError,
        match=r"home \(given as 'home'\) is not an OpenVLA model folder: it has no config.json "
        r"\(expected config.json\)",
    ):
        paths.checked_folder("home", "OpenVLA model folder", ("config.json",))
    (tree / "home" / "config.json").mkdir()
    with pytest.raises(IsADirectoryError, match=r"config.json is a folder, expected a file"):
        paths.checked_folder("home", "OpenVLA model folder", ("config.json",))


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files without read permission")
def test_an_unreadable_file(tree):
    f = tree / "ckpt" / "config.json"
    f.chmod(0)
    try:
        with pytest.raises(PermissionError, match=r"cannot read the model folder file .*config"):
            paths.checked_folder("ckpt", "model folder", ("config.json",))
        with pytest.raises(paths.UnreadableError, match="cannot read the LaMa file"):
            paths.checked_file("ckpt/config.json", "LaMa file")
    finally:
        f.chmod(0o644)


def test_checked_file(tree):
    assert paths.checked_file("~/../file.txt", "LaMa file") == tree / "file.txt"
    with pytest.raises(paths.NotAFileError, match=r"LaMa file .*ckpt .* is a folder"):
        paths.checked_file("ckpt/", "LaMa file")
    with pytest.raises(paths.MissingPathError, match=r"LaMa file .*big-lama.pt .*does not exist"):
        paths.checked_file("big-lama.pt", "LaMa file")


def test_hub_ids_pass_through_and_local_folders_are_checked(tree):
    assert paths.hub_id_or_folder("IDEA-Research/grounding-dino-tiny", "x") == (
        "IDEA-Research/grounding-dino-tiny"
    )
    assert paths.hub_id_or_folder("bert-base-uncased", "x") == "bert-base-uncased"
    # A local folder wins over a hub id of the same spelling, as in transformers.
    assert paths.hub_id_or_folder("ckpt", "x") == str(tree / "ckpt")
    assert paths.hub_id_or_folder(pathlib.Path("ckpt"), "x") == str(tree / "ckpt")
    assert paths.hub_id_or_folder("~/../ckpt/", "x") == str(tree / "ckpt")
    for local in ("./gdino", "~/gdino", "models/gdino/", "a/b/gdino", str(tree / "gdino")):
        with pytest.raises(paths.MissingPathError, match="Grounding DINO model folder .*gdino"):
            paths.hub_id_or_folder(local, "Grounding DINO model folder")
    with pytest.raises(paths.WrongFolderError, match="has no config.json"):
        paths.hub_id_or_folder("home", "SAM2 model folder")


def test_step_folders(tree):
    for n in ("10", "2", "final"):
        (tree / "home" / n).mkdir()
    assert paths.step_folders(tree / "home") == [2, 10]
    assert paths.step_folders(tree / "nowhere") == []
