"""Reading and writing Octo checkpoint directories.

Layout (spec §1.1)::

    <dir>/config.json               training config; ``model`` and ``text_processor`` matter
    <dir>/dataset_statistics.json   {dataset: {"action": {mean, std, ..., mask}, ...}}
    <dir>/example_batch.msgpack     one batch (flax msgpack), fixes input shapes
    <dir>/<step>/default/           orbax parameter checkpoint
    <dir>/tokenizer/                optional HF tokenizer files (``save_pretrained``)

Released checkpoints were written by orbax 0.4 with every leaf aggregated into one
msgpack file ``<step>/default/checkpoint`` (arrays as msgpack ext type 1: [shape, dtype,
bytes]); that file is read directly. Checkpoints written here use today's orbax
(``PyTreeCheckpointer``) and are read back with orbax. Either way the result is checked
against the abstract tree of ``init`` and any missing, extra or mis-shaped leaf raises.
"""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any

import flax.serialization
import jax
import numpy as np

from byovla_jax import paths

REQUIRED_FILES = ("config.json", "dataset_statistics.json", "example_batch.msgpack")
WHAT = "Octo checkpoint folder"


def _path_str(path) -> str:
    return "/".join(str(getattr(k, "key", getattr(k, "idx", k))) for k in path)


def flatten(tree) -> dict[str, Any]:
    """{"a/b/c": leaf} for a nested dict tree."""
    return {_path_str(p): v for p, v in jax.tree_util.tree_leaves_with_path(tree)}


def check_params(params, abstract, where: str = "checkpoint"):
    """Casts ``params`` to the abstract tree's dtypes; raises listing every mismatch.

    Args:
      params: nested dict of arrays (as read from disk).
      abstract: the ``jax.eval_shape`` tree of ``init`` (ShapeDtypeStructs).
    Returns:
      A nested dict with the abstract tree's structure, as numpy arrays.
    """
    got, want = flatten(params), flatten(abstract)
    missing = sorted(set(want) - set(got))
    extra = sorted(set(got) - set(want))
    bad = sorted(k for k in set(got) & set(want) if tuple(np.shape(got[k])) != tuple(want[k].shape))
    if missing or extra or bad:
        lines = [f"{where} does not match the model built from its config:"]
        if missing:
            lines.append(
                f"  missing {len(missing)} keys: {missing[:20]}"
                + (" ..." if len(missing) > 20 else "")
            )
        if extra:
            lines.append(
                f"  extra {len(extra)} keys: {extra[:20]}" + (" ..." if len(extra) > 20 else "")
            )
        for k in bad[:20]:
            lines.append(
                f"  mis-shaped {k}: stored {tuple(np.shape(got[k]))}, "
                f"expected {tuple(want[k].shape)}"
            )
        raise ValueError("\n".join(lines))
    flat = {k: np.asarray(got[k]).astype(want[k].dtype) for k in want}
    return jax.tree_util.tree_map_with_path(lambda p, _: flat[_path_str(p)], abstract)


def find_step(directory: pathlib.Path, step: int | None = None) -> pathlib.Path:
    """The ``<step>/default`` folder: the given step, else the largest numeric one."""
    steps = paths.step_folders(directory)
    if step is None:
        if not steps:
            raise paths.WrongFolderError(
                f"no <step>/default parameter folder in the Octo checkpoint folder {directory}"
            )
        step = steps[-1]
    d = directory / str(step) / "default"
    if not d.is_dir():
        raise paths.MissingPathError(
            f"no parameter folder {d} (steps present: {steps}); pick one with "
            f"load_octo({str(directory)!r}, step=N)"
        )
    return d


def _read(f: pathlib.Path, parse, what: str):
    """``parse(bytes)`` of the file ``f``; an unreadable or malformed file names itself."""
    try:
        return parse(f.read_bytes())
    except OSError as e:
        raise paths.UnreadableError(f"cannot read the {what} {f}: {e.strerror or e}") from e
    except Exception as e:
        raise paths.UnreadableError(
            f"cannot read the {what} {f}: not valid {what.split()[0]} ({type(e).__name__}: {e})"
        ) from e


def _is_aggregated_msgpack(f: pathlib.Path) -> bool:
    if not f.is_file():
        return False
    with open(f, "rb") as fh:
        b = fh.read(1)
    return len(b) == 1 and (0x80 <= b[0] <= 0x8F or b[0] in (0xDE, 0xDF))  # msgpack map


def read_params(default_dir: pathlib.Path):
    """Reads the raw parameter tree (numpy) of a ``<step>/default`` folder."""
    agg = default_dir / "checkpoint"
    if _is_aggregated_msgpack(agg):
        return _read(agg, flax.serialization.msgpack_restore, "msgpack parameter file")
    import orbax.checkpoint as ocp

    default_dir = paths.local_path(default_dir)  # orbax reads relative paths wrongly
    ckptr = ocp.PyTreeCheckpointer()
    try:
        meta = ckptr.metadata(default_dir)
        tree = getattr(meta, "item_metadata", None)
        tree = tree.tree if hasattr(tree, "tree") else (tree if tree is not None else meta)
        restore_args = jax.tree.map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), tree)
        return ckptr.restore(default_dir, args=ocp.args.PyTreeRestore(restore_args=restore_args))
    except Exception as e:
        raise paths.UnreadableError(
            f"cannot read the orbax parameters in {default_dir} ({type(e).__name__}: {e})"
        ) from e


def write_params(default_dir: pathlib.Path, params) -> None:
    """Writes params with orbax (``PyTreeCheckpointer``) to ``<step>/default``."""
    import orbax.checkpoint as ocp

    params = jax.tree.map(np.asarray, params)
    ckptr = ocp.PyTreeCheckpointer()
    ckptr.save(paths.local_path(default_dir), params)
    if hasattr(ckptr, "wait_until_finished"):
        ckptr.wait_until_finished()


def read_example_batch(f: pathlib.Path) -> dict:
    """The example batch of ``example_batch.msgpack`` (numpy leaves), with today's key names.

    Old names are mapped: ``tasks`` -> ``task``, ``observation/pad_mask`` ->
    ``timestep_pad_mask``. ValueError when ``observation`` or ``task`` is missing.
    """
    eb = _read(f, flax.serialization.msgpack_restore, "msgpack example batch")
    if "tasks" in eb and "task" not in eb:  # old name
        eb["task"] = eb.pop("tasks")
    obs = eb.get("observation", {})
    if "timestep_pad_mask" not in obs and "pad_mask" in obs:  # old name
        obs["timestep_pad_mask"] = obs["pad_mask"]
    if "observation" not in eb or "task" not in eb:
        raise ValueError(f"{f} lacks 'observation'/'task' (keys: {sorted(eb)})")
    return eb


def read_statistics(f: pathlib.Path) -> dict:
    """``dataset_statistics.json`` as nested dicts with numpy array leaves."""

    def conv(x):
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        return np.asarray(x)

    return conv(_read(f, json.loads, "JSON dataset statistics"))


def read_config(f: pathlib.Path) -> dict:
    """``config.json`` as a dict, v1.0's head ``pred_horizon`` renamed ``action_horizon``.

    WrongFolderError when it has no ``model`` section (not an Octo training config).
    """
    config = _read(f, json.loads, "JSON checkpoint config")
    if not isinstance(config, dict) or "model" not in config:
        raise paths.WrongFolderError(
            f"{f} is not an Octo checkpoint config: it has no 'model' section "
            f"(keys: {sorted(config) if isinstance(config, dict) else type(config).__name__})"
        )
    hk = config["model"].get("heads", {}).get("action", {}).get("kwargs", {})
    if "pred_horizon" in hk:  # v1.0 name
        hk["action_horizon"] = hk.pop("pred_horizon")
    return config


def resolve_path(path: str | os.PathLike) -> pathlib.Path:
    """A local checkpoint folder, absolute (``paths.local_path``: ``~``, relative to the CWD,
    trailing slashes); ``hf://owner/name`` goes through huggingface_hub."""
    s = os.fspath(path) if isinstance(path, os.PathLike) else path
    if isinstance(s, str) and s.startswith("hf://"):
        return _hub_snapshot(s)
    p = paths.local_path(path)
    if p.is_dir() and not (p / "config.json").exists():
        _explain_step_folders(path, p)
    hint = ""
    if not p.exists() and isinstance(s, str) and paths.is_hub_id(s) and "/" in s:
        hint = f"If you meant the Hugging Face Hub repository, write hf://{s}"
    return paths.checked_folder(path, WHAT, REQUIRED_FILES, hint=hint)


def _explain_step_folders(path, p: pathlib.Path) -> None:
    """Raises ``StepFoldersError`` when ``p`` is a step folder, or holds step folders,
    rather than being an Octo checkpoint folder itself."""
    up = p.parent if p.name == "default" else p
    if up.name.isdigit() and (up.parent / "config.json").exists():
        raise paths.StepFoldersError(
            f"{p} is the step-{up.name} parameter folder of the Octo checkpoint {up.parent}, "
            f"not the checkpoint folder: pass load_octo({str(up.parent)!r}, step={up.name})"
        )
    steps = paths.step_folders(p)
    if not steps:
        return
    whole = [n for n in steps if (p / str(n) / "config.json").exists()]
    if whole:
        pick = f"{p / str(whole[-1])}"
        raise paths.StepFoldersError(
            f"{p} is not an Octo checkpoint folder but holds {len(whole)} of them, one per "
            f"step ({', '.join(map(str, whole))}): pass one step's folder, e.g. "
            f"load_octo({pick!r})"
        )
    raise paths.StepFoldersError(
        f"{p} holds step folders {', '.join(map(str, steps))} but no {', '.join(REQUIRED_FILES)}: "
        "it looks like a training state (orbax CheckpointManager), not an Octo checkpoint "
        "folder. Pass the folder the checkpoint was exported to (the one with config.json and "
        "<step>/default/), and pick a step in it with load_octo(path, step=N)"
    )


def _hub_snapshot(s: str) -> pathlib.Path:
    repo = s[len("hf://") :].strip("/")
    try:
        from huggingface_hub import snapshot_download
    except ImportError as e:  # pragma: no cover - installed with transformers
        raise ImportError("huggingface_hub is needed for hf:// paths") from e
    try:
        return pathlib.Path(snapshot_download(repo, local_files_only=True))
    except Exception:  # not cached: try the network (bounded by the hub's timeouts)
        pass
    try:
        return pathlib.Path(snapshot_download(repo, etag_timeout=30))
    except Exception as e:
        raise FileNotFoundError(
            f"could not download {s} ({type(e).__name__}: {e}). Without network, download "
            f"the repository {repo!r} once elsewhere (files {list(REQUIRED_FILES)} and the "
            f"'<step>/default/' folder) and pass its local folder to load_octo, or place it "
            f"in the Hugging Face cache (HF_HOME, default ~/.cache/huggingface)."
        ) from e
