"""Octo's observation and task tokenizers (spec §2.3-2.4).

``ImageTokenizer``: picks the observation keys matching ``obs_stack_keys`` (regex match at
the start, sorted), stacks the goal images named by ``task_stack_keys`` on the channel axis
(missing goals are zeros, so they normalise to -1), runs SmallStem16 on [B*W, H, W, 6] and
returns tokens [B, W, h*w, 512] (row-major) with mask [B, W, h*w] = OR of the selected
``pad_mask_dict`` flags (all True when absent). Returns None when no key matches.

``LanguageTokenizer``: the T5 encoder (``hf_model``) on ``language_instruction``
(``input_ids``/``attention_mask``), gradient stopped unless ``finetune_encoder``; an
array in its place (f32[B, L, D], e.g. from ``octo_module.encode_language``) is taken as the
encoder's output and the encoder is skipped. The mask is
``pad_mask_dict["language_instruction"]`` broadcast over the 16 tokens; the T5 attention
mask is NOT part of it (padded T5 positions stay tokens).
"""

from __future__ import annotations

import re

import flax
import flax.linen as nn
import jax
import jax.numpy as jnp

from byovla_jax.models.octo.configs import ImageTokenizerConfig, LanguageTokenizerConfig
from byovla_jax.models.octo.t5 import T5Encoder
from byovla_jax.models.octo.vit_encoders import SmallStem16


@flax.struct.dataclass
class TokenGroup:
    """A group of tokens ``[..., n, d]`` with a validity mask ``[..., n]``."""

    tokens: jax.Array
    mask: jax.Array


def regex_filter(patterns, keys) -> list[str]:
    """The ``keys`` that match (at their start) any of ``patterns``, in their order."""
    return [k for k in keys if any(re.match(p, k) for p in patterns)]


def _pad_mask(pad_mask_dict, keys, shape):
    if pad_mask_dict is None or not all(k in pad_mask_dict for k in keys):
        return jnp.ones(shape, bool)
    m = jnp.stack([jnp.asarray(pad_mask_dict[k]).astype(bool) for k in keys], axis=-1)
    return jnp.broadcast_to(jnp.any(m, axis=-1)[..., None], shape)


class ImageTokenizer(nn.Module):
    """Observation images -> ``TokenGroup`` [B, W, h*w, 512] (see the module docstring).

    None when no observation key matches ``obs_stack_keys``.
    """

    config: ImageTokenizerConfig

    @nn.compact
    def __call__(self, observations, tasks, shared_steps: int = 0) -> TokenGroup | None:
        """``shared_steps``: the first timesteps are the same in every row (a shared history;
        see ``BlockTransformer``), so the stem runs on row 0's copy of them only."""
        c = self.config
        obs_keys = regex_filter(c.obs_stack_keys, sorted(observations))
        if not obs_keys:
            return None
        x = jnp.concatenate([observations[k] for k in obs_keys], axis=-1)  # [B, W, H, Wd, C]
        b, w = x.shape[:2]
        if c.task_stack_keys:
            task_keys = regex_filter(c.task_stack_keys, sorted(observations))
            goals = []
            for k in task_keys:
                g = tasks[k] if k in tasks else jnp.zeros_like(observations[k][:, 0])
                goals.append(g)
            g = jnp.concatenate(goals, axis=-1)  # [B, H, Wd, C]
            g = jnp.broadcast_to(g[:, None], (b, w, *g.shape[1:]))
            x = jnp.concatenate([x, g.astype(x.dtype)], axis=-1)
        if c.encoder != "SmallStem16":
            raise ValueError(f"unsupported image encoder {c.encoder!r}")
        enc = SmallStem16(patch_size=c.patch_size, img_norm_type=c.img_norm_type)

        def stem(frames):  # [N, S, H, Wd, C] -> [N, S, h * w, 512]
            y = enc(frames.reshape(-1, *frames.shape[2:]))
            return y.reshape(*frames.shape[:2], -1, y.shape[-1])

        if shared_steps:
            past = stem(x[:1, :shared_steps])
            past = jnp.broadcast_to(past, (b, *past.shape[1:]))
            tokens = jnp.concatenate([past, stem(x[:, shared_steps:])], axis=1)
        else:
            tokens = stem(x)  # [B, W, h * w, 512]
        mask = _pad_mask(observations.get("pad_mask_dict"), obs_keys, tokens.shape[:3])
        return TokenGroup(tokens, mask)


class LanguageTokenizer(nn.Module):
    """The instruction -> ``TokenGroup`` f32[B, L, D], None without one (see the module doc)."""

    config: LanguageTokenizerConfig

    @nn.compact
    def __call__(self, observations, tasks) -> TokenGroup | None:
        if "language_instruction" not in tasks:
            return None
        lang = tasks["language_instruction"]
        if isinstance(lang, dict):
            tokens = T5Encoder(self.config.t5, name="hf_model")(
                lang["input_ids"], lang.get("attention_mask")
            )
        else:  # already embedded: [B, D] or [B, L, D]
            tokens = lang if lang.ndim == 3 else lang[:, None, :]
        if not self.config.finetune_encoder:
            tokens = jax.lax.stop_gradient(tokens)
        mask = _pad_mask(tasks.get("pad_mask_dict"), ["language_instruction"], tokens.shape[:2])
        return TokenGroup(tokens, mask)
