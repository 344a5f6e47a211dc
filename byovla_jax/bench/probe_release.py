"""The release's schedule in the probe benchmark: its probe and its colour search.

The authors' code calls the policy once per image on a batch of K identical copies (one
sample per row, each row its own noise), the original and then every region, with Delta on
the host; a colour costs 2K batch-1 calls.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import perturb, probe
from byovla_jax.editors.recolor import RecolorConfig, draw_colours, fill_colour
from byovla_jax.types import Region


def release_probe(model, key, image, regions: Sequence[Region], k: int, cfg: probe.ProbeConfig):
    """The release's schedule: one call per image (original, then each region) on K copies."""
    w = np.asarray(cfg.weights)

    def delta(a, b):  # the release's numpy Eq. 1
        return float(np.mean(np.sqrt(np.sum(w * (a - b) ** 2, axis=-1))))

    tile = lambda x: jnp.broadcast_to(jnp.asarray(x), (k, *x.shape))  # noqa: E731
    original = np.asarray(model.release_sample(key, tile(image)))  # [K, T, A]
    deltas = []
    for i, r in enumerate(regions):
        ki = jax.random.fold_in(key, i)
        if r.kind == "object":
            pert = _blur_jit(ki, image, r.mask, cfg.blur_sigma_frac)
        else:
            pert = _noise_jit(ki, image, r.mask, cfg.noise_std)
        deltas.append(delta(original, np.asarray(model.release_sample(key, tile(pert)))))
    return deltas


_blur_jit = jax.jit(perturb.blur_in_mask, static_argnums=3)
_noise_jit = jax.jit(perturb.noise_in_mask, static_argnums=3)


def release_colour(model, key, image, mask, k: int, cfg: probe.ProbeConfig, rcfg: RecolorConfig):
    """One colour tried by the release: recolour, K batch-1 calls, noise, K batch-1 calls."""
    colour = np.asarray(draw_colours(key, 1, rcfg))[0]
    recoloured = fill_colour(image, mask, colour)
    noised = _noise_jit(key, recoloured, mask, cfg.noise_std)
    a = [
        np.asarray(model.release_sample(jax.random.PRNGKey(j), recoloured[None]))[0]
        for j in range(k)
    ]
    b = [np.asarray(model.release_sample(jax.random.PRNGKey(j), noised[None]))[0] for j in range(k)]
    w = np.asarray(cfg.weights)
    return float(np.mean(np.sqrt(np.sum(w * (np.stack(a) - np.stack(b)) ** 2, axis=-1))))
