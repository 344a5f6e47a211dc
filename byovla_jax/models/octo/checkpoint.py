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

REQUIRED_FILES = ("config.json", "dataset_statistics.json", "example_batch.msgpack")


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
    steps = sorted(int(p.name) for p in directory.iterdir() if p.is_dir() and p.name.isdigit())
    if step is None:
        if not steps:
            raise FileNotFoundError(f"no <step>/default parameter folder in {directory}")
        step = steps[-1]
    d = directory / str(step) / "default"
    if not d.is_dir():
        raise FileNotFoundError(f"no parameter folder {d} (steps present: {steps})")
    return d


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
        return flax.serialization.msgpack_restore(agg.read_bytes())
    import orbax.checkpoint as ocp

    ckptr = ocp.PyTreeCheckpointer()
    meta = ckptr.metadata(default_dir)
    tree = getattr(meta, "item_metadata", None)
    tree = tree.tree if hasattr(tree, "tree") else (tree if tree is not None else meta)
    restore_args = jax.tree.map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), tree)
    return ckptr.restore(default_dir, args=ocp.args.PyTreeRestore(restore_args=restore_args))


def write_params(default_dir: pathlib.Path, params) -> None:
    """Writes params with orbax (``PyTreeCheckpointer``) to ``<step>/default``."""
    import orbax.checkpoint as ocp

    params = jax.tree.map(np.asarray, params)
    ckptr = ocp.PyTreeCheckpointer()
    ckptr.save(default_dir.absolute(), params)
    if hasattr(ckptr, "wait_until_finished"):
        ckptr.wait_until_finished()


def read_example_batch(f: pathlib.Path) -> dict:
    eb = flax.serialization.msgpack_restore(f.read_bytes())
    if "tasks" in eb and "task" not in eb:  # old name
        eb["task"] = eb.pop("tasks")
    obs = eb.get("observation", {})
    if "timestep_pad_mask" not in obs and "pad_mask" in obs:  # old name
        obs["timestep_pad_mask"] = obs["pad_mask"]
    if "observation" not in eb or "task" not in eb:
        raise ValueError(f"{f} lacks 'observation'/'task' (keys: {sorted(eb)})")
    return eb


def read_statistics(f: pathlib.Path) -> dict:
    def conv(x):
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        return np.asarray(x)

    return conv(json.loads(f.read_text()))


def read_config(f: pathlib.Path) -> dict:
    config = json.loads(f.read_text())
    if "model" not in config:
        raise ValueError(f"{f} has no 'model' section (keys: {sorted(config)})")
    hk = config["model"].get("heads", {}).get("action", {}).get("kwargs", {})
    if "pred_horizon" in hk:  # v1.0 name
        hk["action_horizon"] = hk.pop("pred_horizon")
    return config


def resolve_path(path: str | os.PathLike) -> pathlib.Path:
    """A local checkpoint folder; ``hf://owner/name`` goes through huggingface_hub."""
    s = str(path)
    if s.startswith("hf://"):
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
    p = pathlib.Path(s).expanduser()
    if not p.is_dir():
        raise FileNotFoundError(f"Octo checkpoint folder {p} does not exist")
    missing = [f for f in REQUIRED_FILES if not (p / f).is_file()]
    if missing:
        raise FileNotFoundError(f"Octo checkpoint folder {p} lacks {missing}")
    return p
