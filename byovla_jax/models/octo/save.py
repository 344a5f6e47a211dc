"""Writing an Octo checkpoint directory in the original layout (``load.load_octo`` reads it).

Kept apart from ``load.py`` so that ``model.OctoModel.save`` can call it without an import
circle: this module needs only the model's attributes (``config``, ``octo_config``,
``dataset_statistics``, ``example_batch``, ``params``), never the ``OctoModel`` class.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import pathlib
import shutil
from typing import Any

import flax.serialization
import jax
import numpy as np

from byovla_jax import paths
from byovla_jax.models.octo import checkpoint as ckpt
from byovla_jax.models.octo.configs import T5_BASE


def _np_tree(tree):
    return jax.tree.map(np.asarray, tree)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (np.ndarray, jax.Array, np.generic)):
        return np.asarray(x).tolist()
    return x


def save_octo(
    model: Any, directory, step: int = 0, tokenizer: Any = None, params: dict | None = None
) -> pathlib.Path:
    """Writes a checkpoint directory that ``load_octo`` (and the original layout) reads.

    Writes config.json, dataset_statistics.json, example_batch.msgpack, ``<step>/default``
    (orbax), the T5 config as ``t5_config/config.json`` when the encoder is not t5-base, and
    ``tokenizer/`` when ``tokenizer`` has ``save_pretrained`` (an HF tokenizer).
    ``directory`` may be relative (to the current directory), ``~``-prefixed or a ``Path``;
    the absolute folder is returned.
    """
    d = paths.local_path(directory)
    if d.exists() and not d.is_dir():
        raise paths.NotAFolderError(
            f"cannot save an Octo checkpoint to {d}: it is a file, expected a folder"
        )
    step_dir = d / str(step) / "default"
    if step_dir.exists():
        raise FileExistsError(f"{step_dir} already exists")
    d.mkdir(parents=True, exist_ok=True)
    config = copy.deepcopy(model.config)
    oc = model.octo_config
    tasks = []
    for t in oc.task_tokenizers:
        if t.t5 != T5_BASE:
            sub = f"t5_config_{t.name}" if len(oc.task_tokenizers) > 1 else "t5_config"
            (d / sub).mkdir(exist_ok=True)
            (d / sub / "config.json").write_text(json.dumps(t.t5.to_hf_dict(), indent=2))
            t = dataclasses.replace(t, encoder=sub)
        else:
            t = dataclasses.replace(t, encoder="t5-base")
        tasks.append(t)
    config["model"] = dataclasses.replace(oc, task_tokenizers=tuple(tasks)).to_model_dict()
    (d / "config.json").write_text(json.dumps(config))
    (d / "dataset_statistics.json").write_text(json.dumps(_jsonable(model.dataset_statistics)))
    (d / "example_batch.msgpack").write_bytes(
        flax.serialization.msgpack_serialize(_np_tree(model.example_batch))
    )
    if tokenizer is not None:
        if not hasattr(tokenizer, "save_pretrained"):
            raise ValueError("tokenizer must have save_pretrained (an HF tokenizer) to be saved")
        tdir = d / "tokenizer"
        if tdir.exists():
            shutil.rmtree(tdir)
        tokenizer.save_pretrained(str(tdir))
    ckpt.write_params(step_dir, model.params if params is None else params)
    return d
