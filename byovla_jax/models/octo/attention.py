"""Where Octo's attention weights live in its variable trees, for GradCAM and probes.

Every transformer block ``encoderblock_<k>`` sows its weights f32[B, H, N, N] into the
``intermediates`` collection and adds the ``perturbations`` entry of the same shape to
them (``transformer.py``), so ``jax.grad`` with respect to a zero perturbation is
d(target)/d(attention weights). The paths below are the checkpoint's module names.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

BLOCKS = ("octo_transformer", "BlockTransformer_0", "Transformer_0")
WEIGHTS = ("MultiHeadDotProductAttention_0", "attention_weights")


def layer_path(layer: str) -> tuple[str, ...]:
    """The path of block ``layer``'s weights in ``intermediates`` and ``perturbations``."""
    return (*BLOCKS, layer, *WEIGHTS)


def get(tree, path):
    """The entry of nested dict ``tree`` at ``path`` (a sequence of keys)."""
    for k in path:
        tree = tree[k]
    return tree


def put(tree: dict, path, value) -> dict:
    """A copy of nested dict ``tree`` with ``path`` set to ``value`` (other entries shared)."""
    if not path:
        return value
    out = dict(tree)
    out[path[0]] = put(tree.get(path[0], {}), path[1:], value)
    return out


def merge(base: dict, update: dict) -> dict:
    """``base`` with the leaves of ``update`` put in (nested dicts merged)."""
    out = dict(base)
    for k, v in update.items():
        out[k] = merge(base[k], v) if isinstance(v, dict) and k in base else v
    return out


def layer_weights(intermediates: dict, layer: str) -> jax.Array:
    """f32[B, H, N, N] attention weights of block ``layer`` from a sown ``intermediates``."""
    return get(intermediates, layer_path(layer))[0]


def zero_perturbations(module, observations: dict, tasks: dict, pad) -> dict:
    """The zero ``perturbations`` tree of every block (flax needs all once the collection
    is given). Shapes come from ``jax.eval_shape`` of init: no compute, jittable."""
    shapes = jax.eval_shape(
        lambda: module.init(jax.random.PRNGKey(0), observations, tasks, pad)
    )["perturbations"]
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
