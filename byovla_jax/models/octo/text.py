"""Language tokenization for Octo: instruction strings -> ``{input_ids, attention_mask}``.

Sources, in order of preference (``make_text_processor``):
1. a callable ``str -> (input_ids, attention_mask)`` given by the caller;
2. a tokenizer folder given by the caller (HF files, loaded with ``AutoTokenizer``);
3. ``<checkpoint>/tokenizer/`` (written by ``save_pretrained``, e.g. a small word-level one);
4. the checkpoint config's ``text_processor.tokenizer_name`` (``t5-base``) from the local
   Hugging Face cache (no network).
Outputs are padded with 0 / truncated to the model's text length (16 for the released
models), like Octo's ``HFTokenizer`` (``padding="max_length", truncation=True``).
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from byovla_jax.paths import local_path

TextProcessor = Callable[[Sequence[str]], dict[str, np.ndarray]]


def _fit(ids, mask, length: int):
    ids = np.asarray(ids, np.int32).reshape(-1)[:length]
    mask = np.asarray(mask, np.int32).reshape(-1)[:length]
    out_i = np.zeros(length, np.int32)
    out_m = np.zeros(length, np.int32)
    out_i[: ids.size], out_m[: mask.size] = ids, mask
    return out_i, out_m


def from_callable(fn: Callable[[str], tuple[Any, Any]], length: int) -> TextProcessor:
    """A ``TextProcessor`` from ``fn: str -> (input_ids, attention_mask)``: int32[B, length]
    each, every text's pair padded with 0 or truncated to ``length``.
    """

    def process(texts: Sequence[str]) -> dict[str, np.ndarray]:
        pairs = [_fit(*fn(t), length) for t in texts]
        return {
            "input_ids": np.stack([p[0] for p in pairs]),
            "attention_mask": np.stack([p[1] for p in pairs]),
        }

    return process


def from_hf(tokenizer, length: int) -> TextProcessor:
    """A ``TextProcessor`` from an HF tokenizer: ``input_ids`` and ``attention_mask``,
    int32[B, length] each (padded to ``length`` or truncated).
    """

    def process(texts: Sequence[str]) -> dict[str, np.ndarray]:
        enc = tokenizer(
            list(texts),
            max_length=length,
            padding="max_length",
            truncation=True,
            return_tensors="np",
        )
        return {
            "input_ids": np.asarray(enc["input_ids"], np.int32),
            "attention_mask": np.asarray(enc["attention_mask"], np.int32),
        }

    return process


def _load_hf(name_or_path: str, local_only: bool = True):
    from transformers import AutoTokenizer

    return AutoTokenizer.from_pretrained(name_or_path, local_files_only=local_only)


def make_text_processor(
    tokenizer: Any = None,
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    config: dict | None = None,
    length: int = 16,
) -> TextProcessor:
    """Builds a text processor; raises a clear error naming where to put a tokenizer."""
    if callable(tokenizer) and not isinstance(tokenizer, (str, os.PathLike)):
        if hasattr(tokenizer, "batch_decode"):  # an HF tokenizer object
            return from_hf(tokenizer, length)
        return from_callable(tokenizer, length)
    tried = []
    if tokenizer is not None:
        try:
            p = local_path(tokenizer)  # a folder (relative, ~) or else a hub name
            return from_hf(_load_hf(str(p) if p.exists() else str(tokenizer)), length)
        except Exception as e:
            raise FileNotFoundError(
                f"cannot load the tokenizer {tokenizer!r}: {type(e).__name__}: {e}"
            ) from e
    if checkpoint_dir is not None:
        tdir = pathlib.Path(checkpoint_dir) / "tokenizer"
        tried.append(str(tdir))
        if tdir.is_dir():
            return from_hf(_load_hf(str(tdir)), length)
    tp = (config or {}).get("text_processor") or {}
    name = tp.get("kwargs", {}).get("tokenizer_name")
    if name:
        tried.append(f"{name} (Hugging Face cache, offline)")
        try:
            return from_hf(_load_hf(name), length)
        except Exception:
            pass
    raise FileNotFoundError(
        "no language tokenizer available; tried: "
        + (", ".join(tried) or "nothing configured")
        + ". Put HF tokenizer files (e.g. t5-base's spiece.model/tokenizer.json, via "
        "AutoTokenizer.save_pretrained) in <checkpoint>/tokenizer/, pass tokenizer=<folder>, "
        "or pass a callable str -> (input_ids, attention_mask)."
    )
