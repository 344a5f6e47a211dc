"""Saving and loading Octo checkpoint directories (the released layout)."""

from __future__ import annotations

import functools
import logging
from typing import Any

import jax

from byovla_jax.models.octo import checkpoint as ckpt
from byovla_jax.models.octo.configs import OctoConfig
from byovla_jax.models.octo.inputs import init_args
from byovla_jax.models.octo.model import OctoModel
from byovla_jax.models.octo.octo_module import OctoModule
from byovla_jax.models.octo.save import save_octo  # noqa: F401 - re-exported
from byovla_jax.models.octo.text import make_text_processor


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
