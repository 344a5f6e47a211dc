"""Diffusion noise for Octo's sampler: Octo's own draws and common random numbers."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def octo_noise(rng: jax.Array, shape: tuple[int, ...], steps: int) -> tuple[jax.Array, jax.Array]:
    """Octo's draws from one key: ``rng, k = split(rng)`` before the initial draw and before
    each of the ``steps`` updates. Returns (noise_init ``shape``, noise_steps [steps, *shape])."""
    rng, key = jax.random.split(rng)
    init = jax.random.normal(key, shape)

    def body(r, _):
        r, k = jax.random.split(r)
        return r, jax.random.normal(k, shape)

    _, zs = jax.lax.scan(body, rng, None, length=steps)
    return init, zs


def shared_noise(
    key: jax.Array, num_samples: int, batch: int, window: int, flat: int, steps: int
) -> tuple[jax.Array, jax.Array]:
    """Common random numbers: sample k's noise (from ``fold_in(key, k)``) is the same for every
    batch row and does not depend on ``num_samples`` or ``batch``.

    Returns (noise_init [K, B, W, flat], noise_steps [steps, K, B, W, flat]).
    """

    def one(k):
        z = jax.random.normal(jax.random.fold_in(key, k), (steps + 1, window, flat))
        return z

    z = jax.vmap(one)(jnp.arange(num_samples))  # [K, steps+1, W, flat]
    z = jnp.broadcast_to(z[:, :, None], (num_samples, steps + 1, batch, window, flat))
    return z[:, 0], jnp.moveaxis(z[:, 1:], 1, 0)


