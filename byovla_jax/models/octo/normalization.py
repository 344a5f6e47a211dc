"""Action statistics and Octo's un-normalisation of sampled actions."""

from __future__ import annotations

import jax
import jax.numpy as jnp

NORMALIZATION_TYPES = ("normal", "bounds")


def action_statistics(dataset_statistics: dict, dataset: str) -> dict:
    """``dataset_statistics[dataset]["action"]``; unknown name -> error listing the known ones."""
    if dataset not in dataset_statistics:
        raise ValueError(
            f"unknown dataset {dataset!r} for un-normalisation; this checkpoint has "
            f"statistics for {sorted(dataset_statistics)}"
        )
    stats = dataset_statistics[dataset]
    if "action" not in stats:
        raise ValueError(
            f"dataset_statistics[{dataset!r}] has no 'action' entry (keys: {sorted(stats)})"
        )
    return stats["action"]


def unnormalize(actions: jax.Array, stats: dict, normalization_type: str = "normal") -> jax.Array:
    """Octo's un-normalisation on the masked dims; cut to ``len(mask)`` (spec §4.4)."""
    need = ("mean", "std") if normalization_type == "normal" else ("p01", "p99")
    if normalization_type not in NORMALIZATION_TYPES:
        raise ValueError(
            f"normalization_type must be one of {NORMALIZATION_TYPES}, got {normalization_type!r}"
        )
    missing = [k for k in need if k not in stats]
    if missing:
        raise ValueError(f"action statistics lack {missing} (have {sorted(stats)})")
    ref = stats[need[0]]
    mask = stats["mask"] if "mask" in stats else jnp.ones(jnp.shape(ref), bool)
    mask = jnp.asarray(mask).astype(bool)
    actions = actions[..., : mask.shape[0]]
    if normalization_type == "normal":
        out = actions * jnp.asarray(stats["std"], jnp.float32) + jnp.asarray(
            stats["mean"], jnp.float32
        )
    else:
        lo, hi = jnp.asarray(stats["p01"], jnp.float32), jnp.asarray(stats["p99"], jnp.float32)
        out = (actions + 1) * (hi - lo) / 2 + lo
    return jnp.where(mask, out, actions)


