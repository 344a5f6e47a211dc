"""Octo's transformer: ViT-style pre-LN encoder blocks and the block-wise attention mask.

``MultiHeadDotProductAttention`` keeps the parameter names of flax's module of that name
(``query``/``key``/``value``/``out`` DenseGeneral) but computes the attention weights
explicitly so that they can be inspected (GradCAM, attention maps):

* **sown** as ``intermediates/.../MultiHeadDotProductAttention_0/attention_weights`` (a
  1-tuple holding f32[B, H, N, N], [batch, head, query, key]) when ``apply`` is called with
  ``mutable=["intermediates"]``;
* **perturbable** through flax's ``perturb`` under the ``perturbations`` collection
  (name ``attention_weights``): pass ``{"perturbations": {...: zeros}}`` to ``apply`` and
  ``jax.grad`` with respect to it gives d(target)/d(weights).
Neither changes any output when unused.

The attention mask (spec §2.6) is built in numpy at trace time from the token groups'
names, sizes and rules, including the v1.0 off-by-one group assignment
(``use_correct_attention=False``), then ANDed with the per-key padding mask.

A batch whose rows share their task (one instruction for all, as in the policy's sampler)
can run the task tokens once: ``BlockTransformer(..., shared_prefix=True)`` lays the tokens
out flat (``SharedPrefix``), since no task token attends to an observation or readout token;
the outputs equal the per-row pass's to float rounding. ``shared_steps`` adds the first
timesteps (a history every row shares): no token attends to a later timestep. The weights
are not sown there.
"""

from __future__ import annotations

import dataclasses
import fnmatch
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

# Attention rules between groups.
CAUSAL, CURRENT, STRICT_PAST, ALL, NEVER = "causal", "current", "strict_past", "all", "never"


@dataclasses.dataclass(frozen=True)
class GroupSpec:
    """Name, token count and attention rules ({fnmatch pattern: rule}) of one token group."""

    name: str
    n_tokens: int
    rules: tuple[tuple[str, str], ...]


TASK_RULES = (("task_*", CAUSAL),)
OBS_RULES = (("task_*", CAUSAL), ("obs_*", CAUSAL))


def readout_rules(name: str) -> tuple[tuple[str, str], ...]:
    """A readout group's attention rules: causal on task, observation and its own tokens."""
    return (("task_*", CAUSAL), ("obs_*", CAUSAL), (name, CAUSAL))


def _allow(rule: str, t_query: np.ndarray, t_key: np.ndarray) -> np.ndarray:
    if rule == CAUSAL:
        return t_key <= t_query
    if rule == CURRENT:
        return t_key == t_query
    if rule == STRICT_PAST:
        return t_key < t_query
    if rule == ALL:
        return np.ones(np.broadcast_shapes(t_query.shape, t_key.shape), bool)
    if rule == NEVER:
        return np.zeros(np.broadcast_shapes(t_query.shape, t_key.shape), bool)
    raise ValueError(f"unknown attention rule {rule!r}")


def _first_rule(rules, other_name: str) -> str:
    for pattern, rule in rules:
        if fnmatch.fnmatch(other_name, pattern):
            return rule
    return NEVER


def rule_mask(
    prefix: Sequence[GroupSpec],
    timestep: Sequence[GroupSpec],
    window: int,
    use_correct_attention: bool,
) -> np.ndarray:
    """The group-rule attention mask bool[N, N] (query, key), N = prefix + window * per-step.

    Prefix tokens have timestep -1. A token at local index i is assigned to group
    ``searchsorted(cumsum(sizes), i, side)`` with side "right" (correct) or "left" (v1.0:
    the first token of each group after the first is given to the previous group).
    """
    side = "right" if use_correct_attention else "left"
    group_of, time_of = [], []  # per token: index into `specs`, timestep
    specs = list(prefix) + list(timestep)
    for groups, offset, steps in ((prefix, 0, [-1]), (timestep, len(prefix), range(window))):
        if not groups:
            continue
        sizes = np.cumsum([g.n_tokens for g in groups])
        local = np.searchsorted(sizes, np.arange(sizes[-1]), side=side) + offset
        for t in steps:
            group_of.append(local)
            time_of.append(np.full(local.shape, t))
    group_of, time_of = np.concatenate(group_of), np.concatenate(time_of)
    out = np.zeros((group_of.size, group_of.size), bool)
    for gq in np.unique(group_of):
        rows = np.nonzero(group_of == gq)[0]
        for gk in np.unique(group_of):
            cols = np.nonzero(group_of == gk)[0]
            rule = _first_rule(specs[gq].rules, specs[gk].name)
            out[np.ix_(rows, cols)] = _allow(rule, time_of[rows][:, None], time_of[cols][None, :])
    return out


@dataclasses.dataclass(frozen=True)
class SharedPrefix:
    """Token layout of a batch whose rows share their leading tokens (the task tokens, and
    maybe the history timesteps).

    The tokens are flat, [n_prefix + batch * n_step, d]: the shared tokens once, then every
    row's own tokens. Valid only where no shared token attends to a row's own token (Octo's
    block-causal rules), so the shared tokens are the same in every row at every layer.
    ``BlockTransformer`` builds it with ``shared_prefix=True``.
    """

    batch: int
    n_prefix: int
    n_step: int


def check_shared_steps(shared_steps: int, window: int) -> None:
    """ValueError unless 0 <= shared_steps < window (the current step is never shared)."""
    if not 0 <= shared_steps < window:
        raise ValueError(
            f"shared_steps must be in [0, {window}) for window {window}, got {shared_steps}"
        )


def _heads(t):
    """[B, N, H, hd] -> [B, H, N, hd]: heads-major, so that every (row, head) pair is one
    contiguous matrix for the two attention products (on CPU about 5% of a forward pass
    faster than contracting in the projections' [B, N, H, hd] layout)."""
    return jnp.swapaxes(t, -3, -2)


def _weights(q, k, mask):
    """Attention weights f32[B, H, Nq, Nk] of q [B, H, Nq, hd] on k [B, H, Nk, hd], with
    mask bool[B, 1, Nq, Nk] (True = may attend) or None."""
    logits = jnp.einsum("...hqd,...hkd->...hqk", q, k)
    if mask is not None:
        logits = jnp.where(mask, logits, jnp.finfo(logits.dtype).min)
    return jax.nn.softmax(logits, axis=-1)


def _mix(w, v):
    """The attended values [B, Nq, H, hd] of weights w [B, H, Nq, Nk] and v [B, H, Nk, hd]."""
    return jnp.swapaxes(jnp.einsum("...hqk,...hkd->...hqd", w, v), -3, -2)


class MultiHeadDotProductAttention(nn.Module):
    """Self-attention with flax's parameter names and inspectable weights (see module doc)."""

    num_heads: int
    dropout_rate: float = 0.0

    @nn.compact
    def __call__(
        self, x, mask=None, deterministic: bool = True, layout: SharedPrefix | None = None
    ):
        # x: [B, N, D]; mask: bool[B, 1, N, N] (True = may attend). With ``layout``: x is
        # flat [Np + B * Ns, D] and mask is (prefix mask [1, 1, Np, Np], timestep mask
        # [B, 1, Ns, Np + Ns]); the weights are then neither sown nor perturbable.
        d = x.shape[-1]
        if d % self.num_heads:
            raise ValueError(f"embedding size {d} is not divisible by {self.num_heads} heads")
        hd = d // self.num_heads
        init = nn.initializers.xavier_uniform()

        def proj(name):
            return nn.DenseGeneral((self.num_heads, hd), axis=-1, kernel_init=init, name=name)

        q, k, v = proj("query")(x), proj("key")(x), proj("value")(x)  # [..., H, hd]
        q = q / jnp.sqrt(hd).astype(q.dtype)
        if layout is None:
            w = _weights(_heads(q), _heads(k), mask)
            self.sow("intermediates", "attention_weights", w)
            w = self.perturb("attention_weights", w)
            w = self._dropout(w, deterministic)
            y = _mix(w, _heads(v))
        else:
            y = self._shared_prefix(q, k, v, mask, layout, deterministic)
        return nn.DenseGeneral(d, axis=(-2, -1), kernel_init=init, name="out")(y)

    def _dropout(self, w, deterministic):
        if deterministic or self.dropout_rate <= 0:
            return w
        keep = jax.random.bernoulli(self.make_rng("dropout"), 1.0 - self.dropout_rate, w.shape)
        return jnp.where(keep, w / (1.0 - self.dropout_rate), 0.0)

    def _shared_prefix(self, q, k, v, masks, layout: SharedPrefix, deterministic):
        """Prefix queries on prefix keys (once); timestep queries on [prefix, own] keys."""
        b, n_pre, n_step = layout.batch, layout.n_prefix, layout.n_step
        mask_pre, mask_step = masks

        def split(t):  # [Np + B * Ns, H, hd] -> [1, H, Np, hd], [B, H, Ns, hd]
            return _heads(t[None, :n_pre]), _heads(t[n_pre:].reshape(b, n_step, *t.shape[1:]))

        (qp, qs), (kp, ks), (vp, vs) = split(q), split(k), split(v)

        def with_prefix(t_pre, t_step):  # the shared keys (values) before each row's own
            return jnp.concatenate([jnp.broadcast_to(t_pre, (b, *t_pre.shape[1:])), t_step], 2)

        w_pre = self._dropout(_weights(qp, kp, mask_pre), deterministic)
        y_pre = _mix(w_pre, vp)
        w_step = self._dropout(_weights(qs, with_prefix(kp, ks), mask_step), deterministic)
        y_step = _mix(w_step, with_prefix(vp, vs))
        return jnp.concatenate([y_pre[0], y_step.reshape(b * n_step, *y_step.shape[2:])], 0)


class MlpBlock(nn.Module):
    """The block's FFN [..., d] -> [..., d]: Dense(mlp_dim), gelu, dropout, Dense(d), dropout."""

    mlp_dim: int
    dropout_rate: float = 0.0

    @nn.compact
    def __call__(self, x, deterministic: bool = True):
        d = x.shape[-1]
        init = nn.initializers.xavier_uniform()
        x = nn.Dense(self.mlp_dim, kernel_init=init, bias_init=nn.initializers.normal(1e-6))(x)
        x = nn.gelu(x)  # tanh approximation (flax default), as the reference
        x = nn.Dropout(self.dropout_rate)(x, deterministic=deterministic)
        x = nn.Dense(d, kernel_init=init, bias_init=nn.initializers.normal(1e-6))(x)
        return nn.Dropout(self.dropout_rate)(x, deterministic=deterministic)


class Encoder1DBlock(nn.Module):
    """``encoderblock_<k>``, pre-LN: x + dropout(attention(LN x)), then + MlpBlock(LN x).

    x [B, N, D] with mask bool[B, 1, N, N], or flat with ``layout`` (see
    ``MultiHeadDotProductAttention``); returns the same shape.
    """

    mlp_dim: int
    num_heads: int
    dropout_rate: float = 0.0
    attention_dropout_rate: float = 0.0

    @nn.compact
    def __call__(self, x, mask, deterministic: bool = True, layout: SharedPrefix | None = None):
        y = nn.LayerNorm()(x)
        y = MultiHeadDotProductAttention(self.num_heads, self.attention_dropout_rate)(
            y, mask, deterministic, layout
        )
        y = nn.Dropout(self.dropout_rate)(y, deterministic=deterministic)
        x = x + y
        z = nn.LayerNorm()(x)
        z = MlpBlock(self.mlp_dim, self.dropout_rate)(z, deterministic)
        return x + z


class Transformer(nn.Module):
    """``encoderblock_{k}`` for k < num_layers, then ``encoder_norm``."""

    num_layers: int
    mlp_dim: int
    num_attention_heads: int
    dropout_rate: float = 0.0
    attention_dropout_rate: float = 0.0

    @nn.compact
    def __call__(self, x, mask, train: bool = False, layout: SharedPrefix | None = None):
        for k in range(self.num_layers):
            x = Encoder1DBlock(
                self.mlp_dim,
                self.num_attention_heads,
                self.dropout_rate,
                self.attention_dropout_rate,
                name=f"encoderblock_{k}",
            )(x, mask, deterministic=not train, layout=layout)
        return nn.LayerNorm(name="encoder_norm")(x)


class BlockTransformer(nn.Module):
    """Assembles prefix + per-timestep groups, masks, runs the Transformer, splits back.

    ``prefix``: list of (GroupSpec, TokenGroup [B, n, d]); ``timestep``: list of
    (GroupSpec, TokenGroup [B, W, n, d]). Returns the same structure with output tokens.

    ``shared_prefix=True`` promises that every row has the same prefix (one instruction for
    the whole batch, as in the policy's sampler): the prefix then goes through the
    transformer once instead of B times (``SharedPrefix``), with the same outputs to float
    rounding. ``shared_steps`` (with ``shared_prefix``) promises the same of the first
    timesteps, where each is either identical in every row or padded in every row (a padded
    timestep's keys are masked, so row 0's tokens stand in for it; the outputs at the shared
    timesteps are then row 0's). Where a shared token attends to a later one, or nothing is
    shared, the flags change nothing.
    """

    num_layers: int
    mlp_dim: int
    num_attention_heads: int
    dropout_rate: float = 0.0
    attention_dropout_rate: float = 0.0
    use_correct_attention: bool = True

    @nn.compact
    def __call__(
        self,
        prefix,
        timestep,
        train: bool = False,
        shared_prefix: bool = False,
        shared_steps: int = 0,
    ):
        pspecs = [s for s, _ in prefix]
        tspecs = [s for s, _ in timestep]
        b, w = timestep[0][1].tokens.shape[:2]
        d = timestep[0][1].tokens.shape[-1]
        n_step = sum(s.n_tokens for s in tspecs)
        n_pre = sum(s.n_tokens for s in pspecs)
        pre_tok = [g.tokens for _, g in prefix]
        step_tok = jnp.concatenate([g.tokens for _, g in timestep], axis=2)  # [B, W, n_step, d]
        parts = pre_tok + [step_tok.reshape(b, w * n_step, d)]
        x = jnp.concatenate(parts, axis=1)  # [B, N, d]
        pre_mask = [g.mask.astype(bool) for _, g in prefix]
        step_mask = jnp.concatenate([g.mask.astype(bool) for _, g in timestep], axis=2)
        pad = jnp.concatenate(pre_mask + [step_mask.reshape(b, w * n_step)], axis=1)  # [B, N]
        rules = rule_mask(pspecs, tspecs, w, self.use_correct_attention)
        mask = jnp.logical_and(jnp.asarray(rules)[None, None], pad[:, None, None, :])
        self.sow("intermediates", "attention_mask", mask)  # [B, 1, N, N]
        transformer = Transformer(
            self.num_layers,
            self.mlp_dim,
            self.num_attention_heads,
            self.dropout_rate,
            self.attention_dropout_rate,
        )
        check_shared_steps(shared_steps, w)
        n_sh = n_pre + shared_steps * n_step if shared_prefix else 0  # shared tokens
        if n_sh and not rules[:n_sh, n_sh:].any():
            n = n_pre + w * n_step - n_sh  # each row's own tokens
            flat = jnp.concatenate([x[0, :n_sh], x[:, n_sh:].reshape(b * n, d)], axis=0)
            masks = (mask[:1, :, :n_sh, :n_sh], mask[:, :, n_sh:])
            yf = transformer(flat, masks, train=train, layout=SharedPrefix(b, n_sh, n))
            y_sh = jnp.broadcast_to(yf[None, :n_sh], (b, n_sh, d))
            y = jnp.concatenate([y_sh, yf[n_sh:].reshape(b, n, d)], axis=1)
        else:
            y = transformer(x, mask, train=train)
        out_pre, o = [], 0
        for s, _ in prefix:
            out_pre.append(y[:, o : o + s.n_tokens])
            o += s.n_tokens
        ys = y[:, n_pre:].reshape(b, w, n_step, d)
        out_step, o = [], 0
        for s, _ in timestep:
            out_step.append(ys[:, :, o : o + s.n_tokens])
            o += s.n_tokens
        return out_pre, out_step
