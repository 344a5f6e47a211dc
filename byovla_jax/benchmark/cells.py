"""Finished cells of a benchmark run, saved one by one so that a stopped run can resume.

    store = CellStore(output_dir, config)
    saved = store.load("byovla", "with_mug")     # (row, episodes) or None
    store.save("byovla", "with_mug", row, episodes)

Each cell (method x condition) is written to ``output_dir/cells/<method>__<condition>.json``
as soon as it finishes, with the fingerprint of the settings that made it: the run's config
without the fields that only choose which cells run (``methods``, ``conditions``,
``resume``) and the checkpoint's SHA-256. ``load`` returns a saved cell only when its
fingerprint is the run's; a cell saved with other settings is an error that names the
folder (resuming must never mix two protocols in one table). A trial's outcome depends on
its own keys only, so a resumed table equals one run in one go.
"""

from __future__ import annotations

import hashlib
import json
import pathlib

from byovla_jax.benchmark.report import checkpoint_hash

SELECTION_FIELDS = ("methods", "conditions", "resume")


def fingerprint(config) -> str:
    """SHA-256 of the settings that decide a cell's episodes (``SELECTION_FIELDS`` left out)
    and of the checkpoint's files."""
    settings = {k: v for k, v in config.to_dict().items() if k not in SELECTION_FIELDS}
    text = json.dumps(settings, sort_keys=True, default=str)
    return hashlib.sha256((text + checkpoint_hash(config.checkpoint)).encode()).hexdigest()


class CellStore:
    """The saved cells of one output folder (see the module docstring)."""

    def __init__(self, output_dir, config):
        self.folder = pathlib.Path(output_dir) / "cells"
        self.fingerprint = fingerprint(config)

    def _path(self, method: str, condition: str) -> pathlib.Path:
        return self.folder / f"{method}__{condition}.json"

    def load(self, method: str, condition: str) -> tuple[dict, list[dict]] | None:
        """(the cell's row, its episodes) when saved by a run with the same settings, else
        None when never saved.

        Raises:
          ValueError: the saved cell was made with other settings.
        """
        path = self._path(method, condition)
        if not path.is_file():
            return None
        saved = json.loads(path.read_text())
        if saved.get("fingerprint") != self.fingerprint:
            raise ValueError(
                f"{path} was saved by a run with other settings or another checkpoint; "
                "resume with the same settings, or give another --output_dir"
            )
        return saved["row"], saved["episodes"]

    def save(self, method: str, condition: str, row: dict, episodes: list[dict]) -> None:
        """Writes one finished cell (atomically: a stopped run never leaves half a file)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self._path(method, condition)
        tmp = path.with_suffix(".tmp")
        body = {"fingerprint": self.fingerprint, "row": row, "episodes": episodes}
        tmp.write_text(json.dumps(body, indent=1))
        tmp.replace(path)
