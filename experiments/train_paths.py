"""The training scripts' path checks (``--output_dir``, ``--workdir``, ``--resume``) and the
training log they write beside the checkpoint, shared by ``train_kitchenette_policy.py`` and
``train_libero_policy.py`` (a module without flags, so either script imports it without
defining the other's)."""

from __future__ import annotations

import json
import pathlib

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


def write_training_log(out: pathlib.Path, config, result, data: dict, **extra) -> None:
    """``out/training_log.json``: the config, the losses and milestone log of ``result`` (a
    ``TrainResult``), the training seconds, the frame count and the expert's success rate of
    ``data`` (the demos), and ``extra`` fields; then prints where the checkpoint is."""
    log = {
        "config": config.to_dict(),
        "losses": result.losses,
        "log": result.log,
        "train_seconds": result.log[-1]["elapsed_s"] if result.log else result.seconds,
        "frames": int(len(data["images"])),
        **extra,
        "expert_success": float(data["episode_success"].mean()),
    }
    (out / "training_log.json").write_text(json.dumps(log, indent=1, default=list))
    print(f"saved {out} (training {result.seconds:.0f} s, final loss {result.losses[-1]:.4f})")
