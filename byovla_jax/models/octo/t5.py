"""A T5 encoder in Flax linen with HF-Flax parameter names, and a converter from HF weights.

Octo's language tokenizer is the t5-base encoder (HF ``FlaxT5EncoderModule``), stored in the
Octo checkpoint under ``task_tokenizers_language/hf_model``. transformers 5 has no Flax
models, so this module re-implements the encoder (spec §2.4) with the same parameter tree:

    shared/embedding                                      [vocab, d_model]
    encoder/block/<i>/layer/0/SelfAttention/{q,k,v,o}/kernel
    encoder/block/0/layer/0/SelfAttention/relative_attention_bias/embedding  [buckets, H]
    encoder/block/<i>/layer/{0,1}/layer_norm/weight
    encoder/block/<i>/layer/1/DenseReluDense/{wi,wo}/kernel
    encoder/final_layer_norm/weight

Computation: RMS layer norm (no mean, no bias), unscaled dot-product attention with a
relative position bias computed in block 0 and reused by every block, padding keys masked
with ``finfo.min``, ReLU FFN, pre-norm residuals, final RMS norm.

``params_from_hf_state_dict`` converts a Hugging Face (torch or safetensors) T5 state dict
into this tree; ``load_hf_t5_params(folder)`` reads ``config.json`` + ``model.safetensors``
without importing torch.
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Mapping
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.models.octo.configs import T5Config


def relative_position_bucket(
    relative_position: jax.Array, num_buckets: int, max_distance: int
) -> jax.Array:
    """Bidirectional T5 bucket of ``key - query`` offsets (int32, same shape)."""
    num_buckets //= 2
    buckets = (relative_position > 0).astype(jnp.int32) * num_buckets
    rp = jnp.abs(relative_position)
    max_exact = num_buckets // 2
    is_small = rp < max_exact
    # float32 as the reference; rp >= max_exact > 0 where this branch is used.
    large = max_exact + (
        jnp.log(jnp.maximum(rp, 1).astype(jnp.float32) / max_exact)
        / jnp.log(jnp.float32(max_distance / max_exact))
        * (num_buckets - max_exact)
    )
    large = jnp.minimum(large, num_buckets - 1).astype(jnp.int32)
    return buckets + jnp.where(is_small, rp, large)


class T5LayerNorm(nn.Module):
    """RMS norm: ``weight * x / sqrt(mean(x^2) + eps)``."""

    eps: float = 1e-6

    @nn.compact
    def __call__(self, x):
        w = self.param("weight", nn.initializers.ones, (x.shape[-1],))
        var = jnp.mean(jnp.square(x.astype(jnp.float32)), axis=-1, keepdims=True)
        return w * (x / jnp.sqrt(var + self.eps))


class T5SelfAttention(nn.Module):
    """``SelfAttention``: T5's unscaled multi-head attention with a relative position bias.

    Called on x [B, L, D], mask_bias f32[B, 1, 1, L] (0, or finfo.min at padding keys) and
    position_bias (None in block 0, which computes it when ``has_relative_bias``); returns
    (out [B, L, D], position_bias [B, H, L, L] with mask_bias added, for the later blocks).
    """

    config: T5Config
    has_relative_bias: bool

    def compute_bias(self, n: int) -> jax.Array:
        """Relative position bias [1, H, n, n]."""
        c = self.config
        pos = jnp.arange(n)
        bucket = relative_position_bucket(
            pos[None, :] - pos[:, None],
            c.relative_attention_num_buckets,
            c.relative_attention_max_distance,
        )
        emb = nn.Embed(
            c.relative_attention_num_buckets,
            c.num_heads,
            embedding_init=nn.initializers.normal(c.d_model**-0.5),
            name="relative_attention_bias",
        )
        return jnp.transpose(emb(bucket), (2, 0, 1))[None]

    @nn.compact
    def __call__(self, x, mask_bias, position_bias):
        # x: [B, L, D]; mask_bias: [B, 1, 1, L]; position_bias: [1, H, L, L] or None
        c = self.config
        inner = c.num_heads * c.d_kv

        def dense(n, f, std):
            return nn.Dense(f, use_bias=False, name=n, kernel_init=nn.initializers.normal(std))

        q = dense("q", inner, (c.d_model * c.d_kv) ** -0.5)(x)
        k = dense("k", inner, c.d_model**-0.5)(x)
        v = dense("v", inner, c.d_model**-0.5)(x)
        b, n = x.shape[:2]
        q, k, v = (t.reshape(b, n, c.num_heads, c.d_kv) for t in (q, k, v))
        if position_bias is None:
            position_bias = (
                self.compute_bias(n)
                if self.has_relative_bias
                else jnp.zeros((1, c.num_heads, n, n), x.dtype)
            )
            position_bias = position_bias + mask_bias
        logits = jnp.einsum("bqhd,bkhd->bhqk", q, k) + position_bias  # T5: no 1/sqrt(d)
        w = jax.nn.softmax(logits, axis=-1)
        out = jnp.einsum("bhqk,bkhd->bqhd", w, v).reshape(b, n, inner)
        return dense("o", c.d_model, inner**-0.5)(out), position_bias


class _T5Layers(nn.Module):
    """``block/<i>/layer``: the attention sub-layer ``0`` and the FFN sub-layer ``1``."""

    config: T5Config
    has_relative_bias: bool

    @nn.compact
    def __call__(self, h, mask_bias, position_bias):
        c = self.config
        att = _SubLayer0(c, self.has_relative_bias, name="0")
        h, position_bias = att(h, mask_bias, position_bias)
        h = _SubLayer1(c, name="1")(h)
        return h, position_bias


class _SubLayer0(nn.Module):
    config: T5Config
    has_relative_bias: bool

    @nn.compact
    def __call__(self, h, mask_bias, position_bias):
        n = T5LayerNorm(self.config.layer_norm_epsilon, name="layer_norm")(h)
        y, position_bias = T5SelfAttention(
            self.config, self.has_relative_bias, name="SelfAttention"
        )(n, mask_bias, position_bias)
        return h + y, position_bias


class _DenseReluDense(nn.Module):
    config: T5Config

    @nn.compact
    def __call__(self, x):
        c = self.config
        x = nn.Dense(
            c.d_ff, use_bias=False, name="wi", kernel_init=nn.initializers.normal(c.d_model**-0.5)
        )(x)
        x = nn.relu(x)
        return nn.Dense(
            c.d_model, use_bias=False, name="wo", kernel_init=nn.initializers.normal(c.d_ff**-0.5)
        )(x)


class _SubLayer1(nn.Module):
    config: T5Config

    @nn.compact
    def __call__(self, h):
        n = T5LayerNorm(self.config.layer_norm_epsilon, name="layer_norm")(h)
        return h + _DenseReluDense(self.config, name="DenseReluDense")(n)


class _T5Block(nn.Module):
    config: T5Config
    has_relative_bias: bool

    @nn.compact
    def __call__(self, h, mask_bias, position_bias):
        return _T5Layers(self.config, self.has_relative_bias, name="layer")(
            h, mask_bias, position_bias
        )


class _T5Blocks(nn.Module):
    config: T5Config

    @nn.compact
    def __call__(self, h, mask_bias):
        position_bias = None
        for i in range(self.config.num_layers):
            h, position_bias = _T5Block(self.config, i == 0, name=str(i))(
                h, mask_bias, position_bias
            )
        return h


class _T5Stack(nn.Module):
    config: T5Config

    @nn.compact
    def __call__(self, h, mask_bias):
        h = _T5Blocks(self.config, name="block")(h, mask_bias)
        return T5LayerNorm(self.config.layer_norm_epsilon, name="final_layer_norm")(h)


class T5Encoder(nn.Module):
    """T5 encoder: ``(input_ids int[B, L], attention_mask int|bool[B, L]) -> f32[B, L, d_model]``.

    Padding positions (attention_mask 0) are masked as keys but still produce outputs
    (HF behaviour; Octo keeps them as tokens).
    """

    config: T5Config

    @nn.compact
    def __call__(self, input_ids, attention_mask=None):
        c = self.config
        if attention_mask is None:
            attention_mask = jnp.ones_like(input_ids)
        h = nn.Embed(
            c.vocab_size, c.d_model, embedding_init=nn.initializers.normal(1.0), name="shared"
        )(input_ids.astype(jnp.int32))
        big_neg = jnp.finfo(jnp.float32).min
        mask_bias = jnp.where(attention_mask[:, None, None, :] > 0, 0.0, big_neg).astype(
            jnp.float32
        )
        return _T5Stack(c, name="encoder")(h, mask_bias)


# --------------------------------------------------------------------------------------
# Conversion from Hugging Face weights


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().float().numpy()
    return np.asarray(x, dtype=np.float32)


def params_from_hf_state_dict(state_dict: Mapping[str, Any], config: T5Config) -> dict:
    """Converts an HF T5 (encoder or full) state dict to this module's parameter tree.

    Accepts torch tensors or numpy arrays. torch ``Linear`` weights are [out, in] and are
    transposed to flax [in, out]. Raises on missing keys and on gated/other variants.
    """
    sd = dict(state_dict)
    if any(".DenseReluDense.wi_0." in k for k in sd):
        raise ValueError("gated T5 FFN (wi_0/wi_1, T5 v1.1 / flan) is not supported")

    def get(k):
        if k not in sd:
            raise KeyError(
                f"HF T5 state dict lacks {k!r} (has {len(sd)} keys, e.g. {sorted(sd)[:3]})"
            )
        return _np(sd[k])

    shared = get("shared.weight") if "shared.weight" in sd else get("encoder.embed_tokens.weight")
    blocks = {}
    for i in range(config.num_layers):
        p = f"encoder.block.{i}.layer."
        att = {n: {"kernel": get(f"{p}0.SelfAttention.{n}.weight").T} for n in "qkvo"}
        if i == 0:
            att["relative_attention_bias"] = {
                "embedding": get(f"{p}0.SelfAttention.relative_attention_bias.weight")
            }
        blocks[str(i)] = {
            "layer": {
                "0": {
                    "SelfAttention": att,
                    "layer_norm": {"weight": get(f"{p}0.layer_norm.weight")},
                },
                "1": {
                    "DenseReluDense": {
                        "wi": {"kernel": get(f"{p}1.DenseReluDense.wi.weight").T},
                        "wo": {"kernel": get(f"{p}1.DenseReluDense.wo.weight").T},
                    },
                    "layer_norm": {"weight": get(f"{p}1.layer_norm.weight")},
                },
            }
        }
    params = {
        "shared": {"embedding": shared},
        "encoder": {
            "block": blocks,
            "final_layer_norm": {"weight": get("encoder.final_layer_norm.weight")},
        },
    }
    want = jax.eval_shape(T5Encoder(config).init, jax.random.key(0), jnp.zeros((1, 4), jnp.int32))[
        "params"
    ]
    got_shapes = jax.tree.map(np.shape, params)
    want_shapes = jax.tree.map(lambda s: tuple(s.shape), want)
    if got_shapes != want_shapes:
        raise ValueError(
            f"converted T5 shapes do not match the config: {got_shapes} vs {want_shapes}"
        )
    return jax.tree.map(np.ascontiguousarray, params)


def load_hf_t5_params(folder: str | pathlib.Path) -> tuple[T5Config, dict]:
    """Reads an HF T5 folder (``config.json`` + ``model.safetensors``) without torch."""
    from safetensors.numpy import load_file

    folder = pathlib.Path(folder)
    cfg = T5Config.from_hf_dict(json.loads((folder / "config.json").read_text()))
    files = sorted(folder.glob("*.safetensors"))
    if not files:
        raise FileNotFoundError(f"no *.safetensors file in {folder}")
    sd: dict[str, np.ndarray] = {}
    for f in files:
        sd.update(load_file(str(f)))
    return cfg, params_from_hf_state_dict(sd, cfg)
