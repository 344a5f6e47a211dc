"""OctoTransformer and OctoModule: token groups, the block transformer and the action head.

Data flow (spec §2.2). Inputs use Octo's dict keys: ``observations`` leaves [B, W, ...]
(``image_primary``, ``image_wrist``, ``pad_mask_dict``, ...), ``tasks`` leaves [B, ...]
(``language_instruction`` {``input_ids``, ``attention_mask``}, goal images,
``pad_mask_dict``), ``timestep_pad_mask`` bool[B, W].

1. Task (prefix) groups, one per task tokenizer: T5 tokens -> ``task_<name>_projection``
   + ``task_<name>_pos_embedding`` [1, L, d] -> group ``task_<name>`` (timestep -1).
2. Observation groups, in config order: stem tokens -> ``obs_<name>_projection`` +
   ``obs_<name>_pos_embedding[:, :W]`` [1, max_horizon, n, d]; mask = timestep pad AND
   image pad. Tokenizers whose keys are absent are skipped.
3. v1.5 (``repeat_task_tokens``): the prefix tokens tiled over W as ``obs_task_<name>``
   (mask = prefix mask only), which take the observation attention rules.
4. Readouts: zeros + ``readout_<name>_pos_embedding[:, :W]``, always valid.
5. BlockTransformer: prefix, then per timestep [obs groups..., repeated task, readout];
   block-causal rules; output split back into groups, plus ``task`` (prefix groups
   concatenated) and ``obs`` (all ``obs_*`` timestep groups concatenated on tokens).

The top-level parameter tree has exactly ``octo_transformer`` and ``heads_action``.

Precomputed language: ``tasks["language_instruction"]`` may hold the T5 encoder's output
f32[B, L, D] instead of ``{input_ids, attention_mask}``; the transformer then skips the
encoder (same parameter tree, same result). ``encode_language`` computes that output from
the checkpoint's own encoder, so callers that reuse one instruction for many forward passes
(the policy, the probe) run T5 once per instruction instead of once per row.
"""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp

from byovla_jax import xla
from byovla_jax.models.octo.action_heads import DiffusionActionHead
from byovla_jax.models.octo.configs import LanguageTokenizerConfig, OctoConfig
from byovla_jax.models.octo.t5 import T5Encoder
from byovla_jax.models.octo.tokenizers import ImageTokenizer, LanguageTokenizer, TokenGroup
from byovla_jax.models.octo.transformer import (
    OBS_RULES,
    TASK_RULES,
    BlockTransformer,
    GroupSpec,
    check_shared_steps,
    readout_rules,
)

_POS_INIT = nn.initializers.normal(stddev=0.02)


class OctoTransformer(nn.Module):
    """Token groups in, the block transformer's output groups out (steps 1-5 above)."""

    config: OctoConfig

    @nn.compact
    def __call__(
        self,
        observations,
        tasks,
        timestep_pad_mask,
        train: bool = False,
        shared_prefix: bool = False,
        shared_steps: int = 0,
    ):
        c = self.config
        b, w = timestep_pad_mask.shape
        if w > c.max_horizon:
            raise ValueError(f"window {w} exceeds max_horizon {c.max_horizon}")
        check_shared_steps(shared_steps, w)  # before any tokenizer runs
        timestep_pad_mask = timestep_pad_mask.astype(bool)

        prefix = self._task_groups(observations, tasks)
        timestep = self._observation_groups(
            observations, tasks, timestep_pad_mask, shared_steps if shared_prefix else 0
        )
        if c.repeat_task_tokens:
            timestep += _repeated_task_groups(prefix, w)
        timestep += self._readout_groups(b, w)

        out_pre, out_step = BlockTransformer(
            c.num_layers,
            c.mlp_dim,
            c.num_attention_heads,
            c.dropout_rate,
            c.attention_dropout_rate,
            c.use_correct_attention,
        )(prefix, timestep, train=train, shared_prefix=shared_prefix, shared_steps=shared_steps)
        return _output_groups(prefix, out_pre, timestep, out_step)

    def _task_groups(self, observations, tasks) -> list[tuple[GroupSpec, TokenGroup]]:
        """Step 1: one prefix group per task tokenizer that finds its inputs."""
        d = self.config.token_embedding_size
        prefix = []
        for tc in self.config.task_tokenizers:
            g = LanguageTokenizer(tc, name=f"task_tokenizers_{tc.name}")(observations, tasks)
            if g is None:
                continue
            name = f"task_{tc.name}"
            tok = nn.Dense(d, name=f"{name}_projection")(g.tokens)  # [B, L, d]
            pos = self.param(f"{name}_pos_embedding", _POS_INIT, (1, *tok.shape[-2:]))
            tok = tok + pos
            prefix.append((GroupSpec(name, tok.shape[1], TASK_RULES), TokenGroup(tok, g.mask)))
        return prefix

    def _observation_groups(
        self, observations, tasks, timestep_pad_mask, shared_steps: int
    ) -> list[tuple[GroupSpec, TokenGroup]]:
        """Step 2: one timestep group per observation tokenizer that finds its inputs."""
        c = self.config
        w = timestep_pad_mask.shape[1]
        groups = []
        for oc in c.observation_tokenizers:
            g = ImageTokenizer(oc, name=f"observation_tokenizers_{oc.name}")(
                observations, tasks, shared_steps=shared_steps
            )
            if g is None:
                continue
            name = f"obs_{oc.name}"
            tok = nn.Dense(c.token_embedding_size, name=f"{name}_projection")(g.tokens)
            pos = self.param(
                f"{name}_pos_embedding", _POS_INIT, (1, c.max_horizon, *tok.shape[-2:])
            )
            tok = tok + pos[:, :w]  # [B, W, n, d]
            mask = jnp.logical_and(timestep_pad_mask[:, :, None], g.mask)
            groups.append((GroupSpec(name, tok.shape[2], OBS_RULES), TokenGroup(tok, mask)))
        return groups

    def _readout_groups(self, b: int, w: int) -> list[tuple[GroupSpec, TokenGroup]]:
        """Step 4: the readouts, zeros plus their position embeddings, always valid."""
        c = self.config
        d = c.token_embedding_size
        groups = []
        for rname, n in c.readouts:
            name = f"readout_{rname}"
            pos = self.param(f"{name}_pos_embedding", _POS_INIT, (1, c.max_horizon, n, d))
            tok = jnp.zeros((b, w, n, d), jnp.float32) + pos[:, :w]
            spec = GroupSpec(name, n, readout_rules(name))
            groups.append((spec, TokenGroup(tok, jnp.ones((b, w, n), bool))))
        return groups


def _repeated_task_groups(prefix, w: int) -> list[tuple[GroupSpec, TokenGroup]]:
    """Step 3 (v1.5): the prefix groups tiled over the W timesteps as ``obs_task_<name>``."""
    groups = []
    for spec, g in prefix:
        b = g.tokens.shape[0]
        tok = jnp.broadcast_to(g.tokens[:, None], (b, w, *g.tokens.shape[1:]))
        mask = jnp.broadcast_to(g.mask[:, None], (b, w, g.mask.shape[1]))
        spec = GroupSpec(f"obs_{spec.name}", spec.n_tokens, OBS_RULES)
        groups.append((spec, TokenGroup(tok, mask)))
    return groups


def _output_groups(prefix, out_pre, timestep, out_step) -> dict[str, TokenGroup]:
    """Step 5's output: every group by name, plus ``task`` and ``obs`` concatenated."""
    outputs = {}
    for (spec, g), y in zip(prefix, out_pre, strict=True):
        outputs[spec.name] = TokenGroup(y, g.mask)
    for (spec, g), y in zip(timestep, out_step, strict=True):
        outputs[spec.name] = TokenGroup(y, g.mask)
    if prefix:
        outputs["task"] = TokenGroup(
            jnp.concatenate([outputs[s.name].tokens for s, _ in prefix], axis=1),
            jnp.concatenate([outputs[s.name].mask for s, _ in prefix], axis=1),
        )
    obs_names = [s.name for s, _ in timestep if s.name.startswith("obs_")]
    if obs_names:
        outputs["obs"] = TokenGroup(
            jnp.concatenate([outputs[n].tokens for n in obs_names], axis=2),
            jnp.concatenate([outputs[n].mask for n in obs_names], axis=2),
        )
    return outputs


def language_tokenizer(config: OctoConfig) -> LanguageTokenizerConfig | None:
    """The model's one language tokenizer, or None when it has none or several (several
    would all read ``tasks["language_instruction"]``, so one precomputed output cannot
    stand for them)."""
    if len(config.task_tokenizers) != 1:
        return None
    return config.task_tokenizers[0]


@functools.partial(xla.jit, static_argnums=0)
def _encode(t5_config, hf_params, input_ids, attention_mask):
    return T5Encoder(t5_config).apply({"params": hf_params}, input_ids, attention_mask)


def encode_language(config: OctoConfig, params: dict, language: dict) -> jax.Array:
    """The language tokenizer's T5 output f32[B, L, D] for ``{input_ids, attention_mask}``
    int[B, L], from the model's own weights (``params`` is the full Octo tree). Passing it
    as ``tasks["language_instruction"]`` gives the same transformer outputs as the ids."""
    tc = language_tokenizer(config)
    if tc is None:
        raise ValueError(
            "encode_language needs exactly one language tokenizer, the config has "
            f"{[t.name for t in config.task_tokenizers]}"
        )
    for k in ("input_ids", "attention_mask"):
        if k not in language or jnp.ndim(language[k]) != 2:
            raise ValueError(f"language[{k!r}] must be int[B, L], got {language.get(k)!r}")
    hf = params["octo_transformer"][f"task_tokenizers_{tc.name}"]["hf_model"]
    return _encode(
        tc.t5, hf, jnp.asarray(language["input_ids"]), jnp.asarray(language["attention_mask"])
    )


class OctoModule(nn.Module):
    """The full model: ``octo_transformer`` + ``heads_action``; methods for each use."""

    config: OctoConfig

    def setup(self):
        """``octo_transformer`` and ``heads_action``, named as in the checkpoint."""
        self.octo_transformer = OctoTransformer(self.config)
        self.heads_action = DiffusionActionHead(self.config.head)

    def __call__(self, observations, tasks, timestep_pad_mask, train: bool = False):
        """Transformer outputs; also runs the head once so ``init`` creates its params."""
        out = self.octo_transformer(observations, tasks, timestep_pad_mask, train=train)
        self.heads_action(out[self.config.head.readout_key].tokens, train=train)
        return out

    def run_transformer(self, observations, tasks, timestep_pad_mask, train: bool = False):
        """Token groups by name (``TokenGroup`` [B, (W,) n, d]); the head is not run."""
        return self.octo_transformer(observations, tasks, timestep_pad_mask, train=train)

    def predict_noise(self, readout_tokens, time, noisy_actions, train: bool = False):
        """The score network: eps [.., B, W, H*A] for readout tokens [B, W, n, d]."""
        return self.heads_action(
            readout_tokens, time=time, noisy_actions=noisy_actions, train=train
        )

    def sample_from_readout(
        self, readout_tokens, noise_init, noise_steps, embodiment_action_dim=None
    ):
        """Normalised actions [*S, B, H, A] from readout tokens [B, W, n, d] (head's ``sample``)."""
        return self.heads_action.sample(
            readout_tokens, noise_init, noise_steps, embodiment_action_dim
        )

    def sample(
        self,
        observations,
        tasks,
        timestep_pad_mask,
        noise_init,
        noise_steps,
        embodiment_action_dim=None,
        shared_prefix: bool = False,
        shared_steps: int = 0,
    ):
        """Normalised actions [*S, B, H, A]: one transformer pass, then the DDPM loop.

        ``shared_prefix``: every row has the same task, so the task tokens go through the
        transformer once; ``shared_steps``: so do the first timesteps (a shared history);
        see ``BlockTransformer``. The policy's sampler sets both."""
        out = self.octo_transformer(
            observations,
            tasks,
            timestep_pad_mask,
            train=False,
            shared_prefix=shared_prefix,
            shared_steps=shared_steps,
        )
        return self.heads_action.sample(
            out[self.config.head.readout_key].tokens, noise_init, noise_steps, embodiment_action_dim
        )

    def loss(
        self,
        observations,
        tasks,
        timestep_pad_mask,
        actions,
        action_pad_mask,
        time,
        noise,
        train: bool = True,
    ):
        """(loss, metrics) of ``DiffusionActionHead.loss`` on the transformer's readout tokens
        for one batch (shapes there).
        """
        out = self.octo_transformer(observations, tasks, timestep_pad_mask, train=train)
        return self.heads_action.loss(
            out[self.config.head.readout_key].tokens,
            actions,
            timestep_pad_mask,
            action_pad_mask,
            time,
            noise,
            train=train,
        )
