"""Paths as users type them, resolved once where they enter the package (the bottom layer).

    local_path("runs/ckpt/")            absolute Path: ``~`` expanded, relative to the CWD,
                                         trailing slashes and ``..`` folded (no symlink changes)
    checked_folder(p, what, required)   local_path + it is a folder holding ``required`` files
    checked_file(p, what)               local_path + it is a readable file
    is_hub_id("owner/name")             True for a Hugging Face Hub id that is not a local path
    hub_id_or_folder(name, what)        a Hub id unchanged, else the checked local folder
    step_folders(folder)                the numeric (training step) subfolders, sorted

Every error names the path (as given and as resolved) and what was expected. The classes
subclass the builtin error of the same meaning (``FileNotFoundError``, ...), so existing
``except OSError`` code keeps working, and all of them ``PathError``.
"""

from __future__ import annotations

import os
import pathlib
import re
from collections.abc import Sequence

__all__ = [
    "MissingPathError",
    "NotAFileError",
    "NotAFolderError",
    "PathError",
    "StepFoldersError",
    "UnreadableError",
    "WrongFolderError",
    "checked_file",
    "checked_folder",
    "hub_id_or_folder",
    "is_hub_id",
    "local_path",
    "step_folders",
]

_HUB_ID = re.compile(r"[A-Za-z0-9][\w.-]*(/[A-Za-z0-9][\w.-]*)?")


class PathError(Exception):
    """A path that does not lead to what was expected (the base of the errors below)."""


class MissingPathError(PathError, FileNotFoundError):
    """Nothing at the path."""


class NotAFolderError(PathError, NotADirectoryError):
    """A file where a folder was expected."""


class NotAFileError(PathError, IsADirectoryError):
    """A folder where a file was expected."""


class WrongFolderError(PathError, FileNotFoundError):
    """A folder that is not the expected kind (it lacks the files that kind has)."""


class StepFoldersError(PathError, ValueError):
    """A folder above several step folders where one checkpoint was expected."""


class UnreadableError(PathError, PermissionError):
    """A file that exists but cannot be read (permissions, or not in the expected format)."""


def local_path(path: str | os.PathLike) -> pathlib.Path:
    """``path`` as an absolute ``Path``: ``~`` expanded, relative to the current directory,
    trailing slashes and ``.``/``..`` folded lexically (symlinks are kept as named)."""
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"a path must be a str or os.PathLike, got {type(path).__name__}")
    s = os.fspath(path)
    if isinstance(s, bytes):
        s = os.fsdecode(s)
    if not s.strip():
        raise ValueError("an empty path was given")
    return pathlib.Path(os.path.abspath(os.path.expanduser(s)))


def _named(path, resolved: pathlib.Path) -> str:
    """The resolved path, plus the path as given when it reads differently."""
    given = os.fsdecode(os.fspath(path)) if isinstance(path, (str, bytes, os.PathLike)) else path
    return f"{resolved}" if str(given) == str(resolved) else f"{resolved} (given as {given!r})"


def step_folders(folder: pathlib.Path) -> list[int]:
    """The numeric subfolders of ``folder`` (training steps), ascending; [] if none."""
    try:
        return sorted(int(p.name) for p in folder.iterdir() if p.is_dir() and p.name.isdigit())
    except OSError:
        return []


def _missing(path, p: pathlib.Path, what: str, hint: str) -> MissingPathError:
    where = ""
    parent = next((a for a in p.parents if a.is_dir()), None)
    if parent is not None and parent != p.parent:
        where = f"; the nearest existing folder is {parent}"
    return MissingPathError(f"{what} {_named(path, p)} does not exist{where}{hint}")


def checked_folder(
    path: str | os.PathLike,
    what: str,
    required: Sequence[str] = (),
    *,
    hint: str = "",
) -> pathlib.Path:
    """``local_path(path)`` after checking it is a folder holding every ``required`` file.

    Args:
      path: as the user typed it (str or PathLike).
      what: what the folder should be, for the messages ("Octo checkpoint folder").
      required: file names the folder must hold, each a readable file.
      hint: appended to the missing/wrong-folder messages (how to get such a folder).
    Raises:
      MissingPathError, NotAFolderError, WrongFolderError, UnreadableError (PathError).
    """
    p = local_path(path)
    hint = f". {hint}" if hint else ""
    if not p.exists():
        raise _missing(path, p, what, hint)
    if not p.is_dir():
        also = f"; did you mean its folder {p.parent}?" if p.name in required else ""
        raise NotAFolderError(f"{what} {_named(path, p)} is a file, expected a folder{also}")
    lacking = [f for f in required if not (p / f).exists()]
    if lacking:
        article = "an" if what[:1].lower() in "aeiou" else "a"
        raise WrongFolderError(
            f"{_named(path, p)} is not {article} {what}: it has no {', '.join(lacking)} "
            f"(expected {', '.join(required)}){hint}"
        )
    for f in required:
        _check_readable(p / f, f"{what} file")
    return p


def _check_readable(f: pathlib.Path, what: str) -> None:
    if f.is_dir():
        raise NotAFileError(f"{what} {f} is a folder, expected a file")
    try:
        with open(f, "rb") as fh:
            fh.read(1)
    except OSError as e:
        raise UnreadableError(f"cannot read the {what} {f}: {e.strerror or e}") from e


def checked_file(path: str | os.PathLike, what: str, *, hint: str = "") -> pathlib.Path:
    """``local_path(path)`` after checking it is a readable file (not a folder)."""
    p = local_path(path)
    if not p.exists():
        raise _missing(path, p, what, f". {hint}" if hint else "")
    if p.is_dir():
        raise NotAFileError(f"{what} {_named(path, p)} is a folder, expected a file")
    _check_readable(p, what)
    return p


def is_hub_id(name: str | os.PathLike) -> bool:
    """True when ``name`` reads as a Hub id (``owner/name`` or ``name``) and no local file
    or folder of that name exists (transformers' own rule: a local folder wins)."""
    if not isinstance(name, str) or not _HUB_ID.fullmatch(name):
        return False
    return not os.path.exists(name)


def hub_id_or_folder(
    name: str | os.PathLike, what: str, required: Sequence[str] = ("config.json",)
) -> str:
    """A Hub id (``owner/name``) unchanged; anything else is a local folder, returned as
    its checked absolute path (``checked_folder``), for ``from_pretrained``."""
    if isinstance(name, str) and is_hub_id(name):
        return name
    return str(checked_folder(name, what, required))
