"""Saving and loading Octo checkpoint directories (the released layout)."""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import logging
import pathlib
import shutil
from typing import Any

import flax.serialization
import jax
import numpy as np

from byovla_jax import paths
from byovla_jax.models.octo import checkpoint as ckpt
from byovla_jax.models.octo.configs import T5_BASE, OctoConfig
from byovla_jax.models.octo.inputs import init_args
from byovla_jax.models.octo.model import OctoModel
from byovla_jax.models.octo.octo_module import OctoModule
from byovla_jax.models.octo.text import make_text_processor


def _np_tree(tree):
    return jax.tree.map(np.asarray, tree)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (np.ndarray, jax.Array, np.generic)):
        return np.asarray(x).tolist()
    return x


def save_octo(
    model: OctoModel, directory, step: int = 0, tokenizer: Any = None, params: dict | None = None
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


def load_octo(path, step: int | None = None, *, tokenizer: Any = None) -> OctoModel:
    """Loads an Octo checkpoint directory (or ``hf://owner/name``).

    ``path`` is a str or ``Path``, absolute, relative to the current directory or
    ``~``-prefixed; ``step`` picks a ``<step>/default`` folder (default: the largest).
    A wrong target raises a ``byovla_jax.paths.PathError`` naming the path and what was
    expected (missing, a file, a step folder or a folder of step folders, not an Octo
    checkpoint, unreadable).

    Restores the params against ``jax.eval_shape`` of init on the stored example batch and
    raises listing missing/extra/mis-shaped keys. The text processor is built when one is
    available (see ``text.make_text_processor``); otherwise ``model.text_processor`` is None.
    """
    if step is not None and str(path).startswith("hf://"):
        raise ValueError("a step cannot be given with an hf:// path")
    d = ckpt.resolve_path(path)
    config = ckpt.read_config(d / "config.json")
    example_batch = ckpt.read_example_batch(d / "example_batch.msgpack")
    stats = ckpt.read_statistics(d / "dataset_statistics.json")
    oc = OctoConfig.from_model_dict(config["model"], base_dir=d)
    module = OctoModule(oc)
    abstract = jax.eval_shape(
        functools.partial(module.init, train=False),
        jax.random.PRNGKey(0),
        *init_args(example_batch),
    )["params"]
    default_dir = ckpt.find_step(d, step)
    params = ckpt.check_params(ckpt.read_params(default_dir), abstract, where=str(default_dir))
    lang = example_batch["task"].get("language_instruction")
    length = lang["input_ids"].shape[-1] if isinstance(lang, dict) else 16
    try:
        tp = make_text_processor(tokenizer, checkpoint_dir=d, config=config, length=length)
    except FileNotFoundError as e:
        if tokenizer is not None:
            raise
        if (config.get("text_processor") or {}) or (d / "tokenizer").exists():
            logging.warning("Octo checkpoint %s: no text processor (%s)", d, e)
        tp = None
    return OctoModel(module, params, config, example_batch, stats, tp, directory=d)
