"""Painting colours into a region: the colour search's candidates and the re-paint.

    shade_of(image, mask, shading)            -> None (flat) or the luminance-ratio map
    fill_colour(image, mask, colour, shading) -> uint8[H, W, 3], ``mask`` painted ``colour``
    candidate_batch(k_noise, image, mask, colours, noise_std, shade)
                                              -> uint8[M, 2, H, W, 3], each colour painted,
                                                 and the same with noise in the mask

``shading="flat"`` paints one colour (the paper); ``"keep"`` multiplies it by the region's
local luminance ratio in the frame (``perturb.luminance_ratio``), so shadows survive.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import perturb, xla


def shade_of(image, mask, shading: str):
    """The fill's shade map: None for flat colours, else ``perturb.luminance_ratio`` of
    ``image`` (uint8[H, W, 3]) in ``mask`` (bool[H, W]), f32[H, W]."""
    return None if shading == "flat" else perturb.luminance_ratio(image, mask)


@functools.partial(xla.jit, static_argnums=(3,))
def _shaded_fill(image, mask, colour, shading: str):
    return perturb.fill_in_mask(image, mask, colour, shade_of(image, mask, shading))


def fill_colour(image: np.ndarray, mask: np.ndarray, colour, shading: str = "flat") -> np.ndarray:
    """A copy of ``image`` (uint8[H, W, 3]) with ``mask`` (bool[H, W]) painted ``colour``
    (3 ints in [0, 255]), as when re-applying a cached decision.

    ``shading="keep"`` multiplies the colour by the frame's local luminance ratio in the mask.
    """
    if shading != "flat":
        inputs = jax.device_put((np.asarray(image), mask, np.asarray(colour, np.uint8)))
        return jax.device_get(_shaded_fill(*inputs, shading))
    out = np.array(image, copy=True)
    out[mask] = np.asarray(colour, np.uint8)
    return out


def candidate_batch(k_noise: jax.Array, image, mask, colours, noise_std: float, shade=None):
    """uint8[M, 2, H, W, 3]: per candidate its recoloured image and the same with noise in
    the mask (candidate m's noise from ``k_noise[m]``); ``shade`` as in ``fill_in_mask``."""
    recoloured = jax.vmap(perturb.fill_in_mask, in_axes=(None, None, 0, None))(
        image, mask, colours, shade
    )
    noised = jax.vmap(perturb.noise_in_mask, in_axes=(0, 0, None, None))(
        k_noise, recoloured, mask, noise_std
    )
    return jnp.stack([recoloured, noised], axis=1)
