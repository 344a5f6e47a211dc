"""Append-only sweep results (JSON Lines), safe to resume after a kill.

One row per frame x region:

    {"dataset": str, "episode": int, "step": int, "region": str, "kind": str,
     "delta": float, "policy": str, "config_hash": str, ...extra fields}

Rows are appended and flushed in batches. A sweep killed mid-write can leave a partial
last line; ``ResultsFile`` cuts it off before appending again, and ``read_rows`` skips it,
so a resumed sweep neither duplicates nor loses a row. ``row_key`` is the identity used
to tell which work items are done.

A multi-process sweep writes one file per process (``<path>.p{i}-of-{n}``);
``read_results`` reads a file, a folder or a glob of them as one sweep (every process's file
present, no row in two files).
"""

from __future__ import annotations

import glob
import json
import math
import os
import re
from collections.abc import Iterable, Iterator
from typing import Any

REQUIRED_FIELDS = ("dataset", "episode", "step", "region", "kind", "delta", "policy", "config_hash")
RowKey = tuple[str, int, int, str, str, str]
_PROCESS_FILE = re.compile(r"^(?P<base>.+)\.p(?P<index>\d+)-of-(?P<count>\d+)$")


def row_key(row: dict[str, Any]) -> RowKey:
    """(dataset, episode, step, region, kind, config_hash): one row per key in a results file.

    Region names are unique per (name, kind) (``validate.unique_region_names``).
    """
    return (
        str(row["dataset"]),
        int(row["episode"]),
        int(row["step"]),
        str(row["region"]),
        str(row["kind"]),
        str(row["config_hash"]),
    )


def _encode(row: dict[str, Any]) -> str:
    missing = [f for f in REQUIRED_FIELDS if f not in row]
    if missing:
        raise ValueError(f"result row lacks fields {missing}: {row}")
    d = row["delta"]
    out = dict(row)
    # JSON has no NaN/inf; a non-finite Delta (a policy that returned NaN) is kept as null.
    out["delta"] = float(d) if d is not None and math.isfinite(float(d)) else None
    return json.dumps(out, sort_keys=False, separators=(",", ":"))


def read_rows(path: str | os.PathLike) -> Iterator[dict[str, Any]]:
    """Yields the complete rows of a results file.

    A partial last line (no trailing newline: the trace of a kill) is skipped; a malformed
    line elsewhere raises ValueError naming the file and line.
    """
    path = os.fspath(path)
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    # Everything after the last newline was cut mid-row: drop it.
    for i, line in enumerate(lines[:-1]):
        if not line.strip():
            continue
        try:
            yield json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: line {i + 1} is not valid JSON: {e}") from e


class ResultsFile:
    """An append-only JSONL results file that knows which rows it already holds."""

    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        self._repair()
        self.done: set[RowKey] = set()
        if os.path.exists(self.path):
            for row in read_rows(self.path):
                self.done.add(row_key(row))

    def _repair(self) -> None:
        """Cuts a partial last line (left by a kill) so the next append starts clean."""
        if not os.path.exists(self.path):
            return
        with open(self.path, "rb+") as f:
            data = f.read()
            if data and not data.endswith(b"\n"):
                f.truncate(data.rfind(b"\n") + 1)

    def append(self, rows: Iterable[dict[str, Any]]) -> int:
        """Appends rows not already present; flushes to disk. Returns how many were written."""
        lines = []
        for row in rows:
            k = row_key(row)
            if k in self.done:
                continue
            lines.append(_encode(row) + "\n")
            self.done.add(k)
        if lines:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write("".join(lines))
                f.flush()
                os.fsync(f.fileno())
        return len(lines)


def results_files(spec: str | os.PathLike) -> list[str]:
    """The results files ``spec`` names, sorted: a file, a glob pattern, or a folder (its
    ``*.jsonl`` files and per-process files ``*.jsonl.p{i}-of-{n}``).

    Raises FileNotFoundError when it names none, ValueError when the per-process files of a
    sweep are incomplete (a process that did not finish, or a file left elsewhere).
    """
    spec = os.fspath(spec)
    if os.path.isdir(spec):
        names = sorted(os.listdir(spec))
        files = [
            os.path.join(spec, n)
            for n in names
            if n.endswith(".jsonl")
            or ((m := _PROCESS_FILE.match(n)) is not None and m["base"].endswith(".jsonl"))
        ]
    elif any(c in spec for c in "*?["):
        files = sorted(f for f in glob.glob(spec) if os.path.isfile(f))
    else:
        files = [spec] if os.path.isfile(spec) else []
    if not files:
        raise FileNotFoundError(
            f"no sweep results at {spec!r} (give a .jsonl file, a folder of them or a glob)"
        )
    _check_process_files(files)
    return files


def _check_process_files(files: list[str]) -> None:
    shares: dict[tuple[str, int], set[int]] = {}
    for f in files:
        m = _PROCESS_FILE.match(f)
        if m:
            shares.setdefault((m["base"], int(m["count"])), set()).add(int(m["index"]))
    for (base, count), have in sorted(shares.items()):
        missing = sorted(set(range(count)) - have)
        if missing:
            raise ValueError(
                f"{base}: the results of processes {missing} of {count} are missing "
                f"(expected {base}.p{{i}}-of-{count} for i < {count})"
            )


def read_results(spec: str | os.PathLike) -> tuple[list[str], list[dict[str, Any]]]:
    """(files, rows): the rows of every file of ``results_files(spec)``, as one sweep.

    Raises ValueError for a row without the required fields or a row key in two files
    (e.g. a one-process and a multi-process sweep of one config in one folder).
    """
    files = results_files(spec)
    rows: list[dict[str, Any]] = []
    seen: dict[RowKey, str] = {}
    for f in files:
        for row in read_rows(f):
            missing = [k for k in REQUIRED_FIELDS if k not in row]
            if missing:
                raise ValueError(f"{f}: a row lacks {missing}; is it a sweep results file?")
            k = row_key(row)
            if k in seen:
                raise ValueError(f"row {k} is in both {seen[k]} and {f}; read one sweep at a time")
            seen[k] = f
            rows.append(row)
    return files, rows
