"""Batched greedy decoding with an explicit KV cache (left- or right-padded rows)."""

from __future__ import annotations

import inspect
from typing import Any

import torch


def _cache_kwarg(module: torch.nn.Module) -> str:
    """transformers 5 renamed ``past_key_values`` to ``cache``; remote code may use either."""
    params = inspect.signature(module.forward).parameters
    return "cache" if "cache" in params else "past_key_values"


def _output_cache(out: Any) -> Any:
    cache = getattr(out, "cache", None)
    if cache is None:
        cache = getattr(out, "past_key_values", None)
    return cache


def _step_module(model: torch.nn.Module) -> torch.nn.Module:
    """The module that runs one cached text step for the whole batch.

    Prismatic/OpenVLA models hold a full causal LM in ``language_model`` and their own
    ``forward`` refuses cached steps with batch > 1, so steps go to the language model.
    Llava-style models (whose ``language_model`` has no head) take steps themselves.
    """
    lm = getattr(model, "language_model", None)
    if isinstance(lm, torch.nn.Module) and hasattr(lm, "get_output_embeddings"):
        if lm.get_output_embeddings() is not None:
            return lm
    return model


def padding_side(attention_mask: torch.Tensor) -> str:
    """'left' or 'right' for a 0/1 mask int[B, L] (unpadded counts as 'right')."""
    mask = attention_mask.bool()
    lengths = mask.sum(1)
    if bool((lengths == 0).any()):
        raise ValueError("a prompt row has no tokens (attention mask all zero)")
    pos = torch.arange(mask.shape[1], device=mask.device)
    if bool((mask == (pos[None] < lengths[:, None])).all()):
        return "right"
    if bool((mask == (pos[None] >= (mask.shape[1] - lengths)[:, None])).all()):
        return "left"
    raise ValueError("attention mask is neither left- nor right-padded (holes inside a row)")


def append_token(
    input_ids: torch.Tensor, attention_mask: torch.Tensor, token_id: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Append ``token_id`` after the last real token of each row that does not end with it.

    Works for left- and right-padded batches (int64[B, L] -> int64[B, L + 1]); pad
    positions get id 0 (masked out).
    """
    side = padding_side(attention_mask)
    b, length = input_ids.shape
    lengths = attention_mask.long().sum(1)  # [B]
    if side == "left":
        last = input_ids[:, -1]
    else:
        last = input_ids[torch.arange(b), lengths - 1]
    needs = last != token_id  # [B]
    if not bool(needs.any()):  # every row already ends with the token: keep the shape
        return input_ids, attention_mask
    new_len = lengths + needs.long()
    ids = torch.zeros((b, length + 1), dtype=input_ids.dtype, device=input_ids.device)
    mask = torch.zeros((b, length + 1), dtype=attention_mask.dtype, device=attention_mask.device)
    for i in range(b):
        n, m = int(lengths[i]), int(new_len[i])
        real = input_ids[i, length - n :] if side == "left" else input_ids[i, :n]
        row = torch.cat([real, input_ids.new_full((m - n,), token_id)])
        if side == "left":
            ids[i, length + 1 - m :], mask[i, length + 1 - m :] = row, 1
        else:
            ids[i, :m], mask[i, :m] = row, 1
    return ids, mask


@torch.no_grad()
def greedy_decode(
    model: torch.nn.Module,
    input_ids: torch.Tensor,
    attention_mask: torch.Tensor,
    pixel_values: torch.Tensor,
    num_tokens: int,
) -> torch.Tensor:
    """Greedy decoding of ``num_tokens`` tokens for a padded batch -> int64[B, num_tokens].

    Args:
      model: a vision-language causal LM whose ``forward(input_ids, attention_mask,
        pixel_values, use_cache=True)`` returns ``logits`` [B, L', V] over the full
        (multimodal) sequence and a KV cache. Image tokens may be inserted by the model
        (Prismatic: after BOS) or already sit in ``input_ids`` (Llava).
      input_ids: int64[B, L], left- or right-padded.
      attention_mask: int[B, L], 1 on real tokens.
      pixel_values: float[B, C, h, w], already normalised, in the model's dtype.
      num_tokens: how many tokens to decode per row.

    Each row decodes as it would alone: the prefill is called without a cache (the
    model creates one), pads stay masked, and every cached step passes the row's own
    next position (one past its last real token; the prefill numbered positions by
    index, and rotary attention only sees differences, so left pads shift nothing).
    """
    if input_ids.ndim != 2 or attention_mask.shape != input_ids.shape:
        raise ValueError(
            f"input_ids and attention_mask must both be [B, L], got {tuple(input_ids.shape)} "
            f"and {tuple(attention_mask.shape)}"
        )
    if pixel_values.shape[0] != input_ids.shape[0]:
        raise ValueError(f"{pixel_values.shape[0]} images for {input_ids.shape[0]} prompts")
    side = padding_side(attention_mask)
    b, length = input_ids.shape
    dev = input_ids.device
    lengths = attention_mask.long().sum(1)  # [B]

    out = model(
        input_ids=input_ids,
        attention_mask=attention_mask,
        pixel_values=pixel_values,
        use_cache=True,
    )
    logits, cache = out.logits, _output_cache(out)  # [B, L', V]
    if cache is None and num_tokens > 1:
        raise RuntimeError(f"{type(model).__name__} returned no KV cache from its prefill")
    full = logits.shape[1]
    inserted = full - length  # image positions the model inserted itself
    if inserted < 0:
        raise RuntimeError(f"model returned {full} positions for {length} input tokens")
    pos = torch.arange(full, device=dev)[None]  # [1, L']
    if side == "right":
        real = lengths + inserted  # [B]
        mm_mask = pos < real[:, None]
        last = real - 1
    else:
        mm_mask = pos >= (full - lengths - inserted)[:, None]
        last = torch.full((b,), full - 1, device=dev)
    mm_mask = mm_mask.to(attention_mask.dtype)  # [B, L']
    token = logits[torch.arange(b, device=dev), last].argmax(-1)  # [B]
    tokens = [token]

    step = _step_module(model)
    cache_kw = _cache_kwarg(step)
    ones = torch.ones((b, 1), dtype=mm_mask.dtype, device=dev)
    for s in range(1, num_tokens):
        mm_mask = torch.cat([mm_mask, ones], dim=1)  # [B, L' + s]
        out = step(
            input_ids=token[:, None],
            attention_mask=mm_mask,
            position_ids=(last + s)[:, None],
            use_cache=True,
            **{cache_kw: cache},
        )
        cache = _output_cache(out)
        token = out.logits[:, -1].argmax(-1)
        tokens.append(token)
    return torch.stack(tokens, dim=1)
