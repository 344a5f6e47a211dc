"""The training scripts' path checks (``--output_dir``, ``--workdir``, ``--resume``), shared
by ``train_kitchenette_policy.py`` and ``train_libero_policy.py`` (a module without flags, so
either script imports it without defining the other's)."""

from __future__ import annotations

from absl import app

from byovla_jax import paths


def check_paths(output_dir: str, workdir: str | None, overwrite: bool, resume: bool):
    """``(output_dir, workdir)`` as absolute paths (relative to the CWD, ``~``), or a
    UsageError naming the flag, the path and what was expected; checked before any work."""
    try:
        out = paths.local_path(output_dir)
        work = paths.local_path(workdir) if workdir else None
    except ValueError as e:
        raise app.UsageError(f"--output_dir/--workdir: {e}") from e
    if out.exists() and not out.is_dir():
        raise app.UsageError(f"--output_dir {out} is a file, expected a checkpoint folder")
    if out.exists() and not overwrite:
        raise app.UsageError(f"--output_dir {out} exists; pass --overwrite to replace it")
    if work is not None and work.exists() and not work.is_dir():
        raise app.UsageError(f"--workdir {work} is a file, expected a folder")
    if resume:
        if work is None:
            raise app.UsageError("--resume needs --workdir (the folder of the run to continue)")
        if not paths.step_folders(work / "state"):
            raise app.UsageError(
                f"--resume: no saved training state in {work / 'state'} (expected step folders "
                "written by an earlier run with this --workdir)"
            )
    return out, work
