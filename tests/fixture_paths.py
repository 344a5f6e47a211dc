"""Where the tests' data live (inside the repository), and which skips mean a missing file."""

from __future__ import annotations

import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]
FIXTURES = pathlib.Path(__file__).resolve().parent / "fixtures"

# A skip that blames a missing file means the checkout is incomplete: fail instead.
_MISSING_FILE_WORDS = ("not found", "no such file", "is absent", "missing fixture", "shared folder")


def missing_file_skip(reason: str) -> bool:
    r = reason.lower()
    return any(w in r for w in _MISSING_FILE_WORDS)
