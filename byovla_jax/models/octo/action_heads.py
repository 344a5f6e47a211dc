"""Octo's diffusion action head (spec §3.1): score network, DDPM sampling and loss.

The readout tokens [B, W, 1, d] are averaged over the token axis -> embedding [B, W, d].
The score network ``diffusion_model`` maps (t, embedding, noisy flat action x [.., 28]) to
the predicted noise: FourierFeatures(t) [cos, sin] -> ``cond_encoder`` MLP -> concat
[cond, embedding, x] -> ``reverse_network`` MLPResNet.

Sampling takes its noise explicitly (``noise_init`` [*S, B, W, A*H] and ``noise_steps``
[steps, *S, B, W, A*H], index 0 = the step with time ``steps - 1``), so both Octo's own key
plumbing (``octo_noise``) and common random numbers shared across batch rows
(``shared_noise``) are just different ways of drawing the same arrays.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.models.octo.configs import DiffusionHeadConfig


def cosine_beta_schedule(timesteps: int, s: float = 0.008) -> jax.Array:
    """Octo's cosine schedule in float32: betas [timesteps], clipped to [0, 0.999]."""
    t = jnp.linspace(0, timesteps, timesteps + 1) / timesteps
    ac = jnp.cos((t + s) / (1 + s) * jnp.pi * 0.5) ** 2
    ac = ac / ac[0]
    return jnp.clip(1 - ac[1:] / ac[:-1], 0, 0.999)


def schedule(steps: int):
    """(betas, alphas, alpha_hats), each f32[steps]."""
    betas = cosine_beta_schedule(steps)
    alphas = 1 - betas
    return betas, alphas, jnp.cumprod(alphas)


def _default_init():
    return nn.initializers.xavier_uniform()


class FourierFeatures(nn.Module):
    """``time_preprocess``: time features [..., output_size] = [cos f, sin f] of x [..., 1].

    ``learnable``: f = 2 pi x W^T with ``kernel`` W [output_size // 2, 1] (init N(0, 0.2^2));
    else fixed frequencies f_k = x exp(-k log(10000) / (output_size // 2 - 1)).
    """

    output_size: int
    learnable: bool = True

    @nn.compact
    def __call__(self, x):
        # x: [..., 1] float time
        if self.learnable:
            w = self.param(
                "kernel", nn.initializers.normal(0.2), (self.output_size // 2, x.shape[-1])
            )
            f = 2 * jnp.pi * x @ w.T
        else:
            half = self.output_size // 2
            f = jnp.log(10000) / (half - 1)
            f = jnp.exp(jnp.arange(half) * -f)
            f = x * f
        return jnp.concatenate([jnp.cos(f), jnp.sin(f)], axis=-1)


class MLP(nn.Module):
    """Dense layers of widths ``hidden_dims``, swish between them (and after the last with
    ``activate_final``): [..., in] -> [..., hidden_dims[-1]]. Octo's ``cond_encoder``.
    """

    hidden_dims: tuple[int, ...]
    activate_final: bool = False

    @nn.compact
    def __call__(self, x):
        for i, size in enumerate(self.hidden_dims):
            x = nn.Dense(size, kernel_init=_default_init())(x)
            if i + 1 < len(self.hidden_dims) or self.activate_final:
                x = nn.swish(x)
        return x


class MLPResNetBlock(nn.Module):
    """Residual block [..., features] -> [..., features].

    Dropout (when ``dropout_rate``), LayerNorm (when ``use_layer_norm``), Dense(4 * features),
    swish, Dense(features), plus the input (through a Dense when its width is not ``features``).
    """

    features: int
    dropout_rate: float = 0.0
    use_layer_norm: bool = True

    @nn.compact
    def __call__(self, x, train: bool = False):
        residual = x
        if self.dropout_rate > 0:
            x = nn.Dropout(self.dropout_rate)(x, deterministic=not train)
        if self.use_layer_norm:
            x = nn.LayerNorm()(x)
        x = nn.Dense(self.features * 4)(x)
        x = nn.swish(x)
        x = nn.Dense(self.features)(x)
        if residual.shape != x.shape:
            residual = nn.Dense(self.features)(residual)
        return residual + x


class MLPResNet(nn.Module):
    """``reverse_network``: Dense(hidden_dim), ``num_blocks`` ``MLPResNetBlock``, swish,
    Dense(out_dim): [..., in] -> [..., out_dim].
    """

    num_blocks: int
    out_dim: int
    hidden_dim: int
    dropout_rate: float = 0.0
    use_layer_norm: bool = True

    @nn.compact
    def __call__(self, x, train: bool = False):
        x = nn.Dense(self.hidden_dim, kernel_init=_default_init())(x)
        for _ in range(self.num_blocks):
            x = MLPResNetBlock(self.hidden_dim, self.dropout_rate, self.use_layer_norm)(x, train)
        x = nn.swish(x)
        return nn.Dense(self.out_dim, kernel_init=_default_init())(x)


class ScoreActor(nn.Module):
    """``diffusion_model``, the score network: predicted noise f32[..., A*H].

    Called on readout embeddings ``obs_enc`` [..., d] (broadcast over leading sample axes),
    noisy flat actions [..., A*H] and integer diffusion time [..., 1]; see the module docstring.
    """

    config: DiffusionHeadConfig

    @nn.compact
    def __call__(self, obs_enc, actions, time, train: bool = False):
        # obs_enc [..., d] (broadcast over leading sample axes), actions [..., A*H], time [..., 1]
        c = self.config
        t_ff = FourierFeatures(c.time_dim, learnable=True, name="time_preprocess")(
            time.astype(jnp.float32)
        )
        cond = MLP((2 * c.time_dim, c.time_dim), name="cond_encoder")(t_ff)
        obs_enc = jnp.broadcast_to(obs_enc, cond.shape[:-1] + obs_enc.shape[-1:])
        x = jnp.concatenate([cond, obs_enc, actions], axis=-1)
        return MLPResNet(
            c.num_blocks,
            c.action_dim * c.action_horizon,
            c.hidden_dim,
            c.dropout_rate,
            c.use_layer_norm,
            name="reverse_network",
        )(x, train)


class DiffusionActionHead(nn.Module):
    """Parameters under ``heads_action/diffusion_model``; see the module docstring."""

    config: DiffusionHeadConfig

    def setup(self):
        """The score network and the cosine schedule (betas, alphas, alpha_hats: f32[steps])."""
        self.diffusion_model = ScoreActor(self.config)
        self.betas, self.alphas, self.alpha_hats = schedule(self.config.diffusion_steps)

    def embed(self, readout_tokens):
        """[B, W, n, d] readout tokens -> [B, W, d]."""
        return readout_tokens.mean(axis=-2)

    def score(self, emb, noisy_actions, time, train: bool = False):
        """Predicted noise for embeddings ``emb [B, W, d]`` (see ``__call__``)."""
        return self.diffusion_model(emb, noisy_actions, time, train=train)

    def __call__(self, readout_tokens, time=None, noisy_actions=None, train: bool = False):
        """Predicted noise ``eps [.., B, W, A*H]`` for integer ``time [.., B, W, 1]``."""
        emb = self.embed(readout_tokens)
        c = self.config
        if time is None:
            time = jnp.zeros((*emb.shape[:2], 1), jnp.float32)
        if noisy_actions is None:
            noisy_actions = jnp.zeros(
                (*emb.shape[:2], c.action_dim * c.action_horizon), jnp.float32
            )
        return self.diffusion_model(emb, noisy_actions, time, train=train)

    def sample(self, readout_tokens, noise_init, noise_steps, embodiment_action_dim=None):
        """DDPM sampling with explicit noise; returns [*S, B, H, A] for the LAST window step.

        Args:
          readout_tokens: [B, W, n, d].
          noise_init: [*S, B, W, A*H] initial draw.
          noise_steps: [steps, *S, B, W, A*H]; entry i is used at time ``steps - 1 - i``.
          embodiment_action_dim: action dims >= this are not sampled (Octo's masking).
        """
        c = self.config
        emb = self.embed(readout_tokens)  # [B, W, d]
        flat = c.action_dim * c.action_horizon
        if noise_init.shape[-1] != flat or noise_init.shape[-3:-1] != emb.shape[:2]:
            raise ValueError(
                f"noise_init must end with [B, W, {flat}] = {(*emb.shape[:2], flat)}, "
                f"got {noise_init.shape}"
            )
        if noise_steps.shape != (c.diffusion_steps, *noise_init.shape):
            raise ValueError(
                f"noise_steps must have shape {(c.diffusion_steps, *noise_init.shape)}, "
                f"got {noise_steps.shape}"
            )
        # Every window step is denoised from its own readout alone and only the last is
        # returned: denoise just that one (same values, 1 / W of the work).
        emb, noise_init, noise_steps = (
            emb[:, -1:],
            noise_init[..., -1:, :],
            noise_steps[..., -1:, :],
        )
        mask = np.ones((c.action_horizon, c.action_dim), bool)
        if embodiment_action_dim is not None:
            mask[:, embodiment_action_dim:] = False
        mask = jnp.asarray(mask.reshape(flat))
        times = jnp.arange(c.diffusion_steps - 1, -1, -1, dtype=jnp.int32)
        # Flax modules cannot be called inside a raw jax transform: unbind and apply.
        module, variables = self.unbind()

        def step(x, inp):
            t, z = inp
            eps = module.apply(
                variables,
                emb,
                x,
                jnp.broadcast_to(t, (*x.shape[:-1], 1)),
                method=DiffusionActionHead.score,
            )
            a1 = 1 / jnp.sqrt(self.alphas[t])
            a2 = (1 - self.alphas[t]) / jnp.sqrt(1 - self.alpha_hats[t])
            x = a1 * (x - a2 * eps)
            x = x + (t > 0) * (jnp.sqrt(self.betas[t]) * z)
            x = jnp.clip(x, -c.max_action, c.max_action)
            x = jnp.where(mask, x, jnp.sqrt(1 - self.alpha_hats[t]) * z)
            return x, None

        x, _ = jax.lax.scan(step, noise_init, (times, noise_steps))
        x = x.reshape(*x.shape[:-1], c.action_horizon, c.action_dim)
        return x[..., -1, :, :]

    def loss(
        self,
        readout_tokens,
        actions,
        timestep_pad_mask,
        action_pad_mask,
        time,
        noise,
        train: bool = False,
    ):
        """Octo's eps-prediction MSE with given diffusion times and noise.

        Args:
          readout_tokens: [B, W, n, d]; actions: normalised [B, W, H, A];
          timestep_pad_mask: bool[B, W]; action_pad_mask: bool[B, W, H, A];
          time: int[S, B, W, 1] in [0, steps); noise: [S, B, W, H*A].
        Returns:
          (loss, metrics): loss = masked mean of (eps - noise)^2 times ``action_dim``
          (Octo sums over the action dimension instead of averaging).
        """
        c = self.config
        b, w = actions.shape[:2]
        flat = jnp.clip(actions.reshape(b, w, -1), -c.max_action, c.max_action)
        ah = self.alpha_hats[time[..., 0]][..., None]
        noisy = jnp.sqrt(ah) * flat[None] + jnp.sqrt(1 - ah) * noise
        eps = self(readout_tokens, time=time, noisy_actions=noisy, train=train)
        mask = jnp.logical_and(timestep_pad_mask[:, :, None, None], action_pad_mask)
        mask = jnp.broadcast_to(mask.reshape(b, w, -1)[None], eps.shape).astype(jnp.float32)
        se = jnp.square(eps - noise)
        mse = jnp.sum(se * mask) / jnp.clip(jnp.sum(mask), 1e-5, None)
        return mse * c.action_dim, {"mse": mse, "loss": mse * c.action_dim}
