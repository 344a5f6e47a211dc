"""Named random streams: every random draw gets a key of its own, derived from its name.

``jax.random.split(key, n)`` ties a draw to its position in a split: with JAX's default
(non-partitionable) key splitting ``split(k, 3)`` equals ``split(k, 6)[:3]``, so two draws
made from splits of different sizes of one key can silently coincide. Here every draw folds
a stable hash of its name into the parent key instead, so adding, removing or reordering
draws never changes the others:

    k_pose, k_light = named_keys(key, "task_pose", "lighting")
"""

from __future__ import annotations

import zlib

import jax
import numpy as np


def name_id(name: str) -> int:
    """A stable 31-bit id of ``name`` (CRC-32), the same on every machine and run."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a random stream needs a non-empty string name, got {name!r}")
    return zlib.crc32(name.encode()) & 0x7FFFFFFF


def named_key(key: jax.Array, name: str) -> jax.Array:
    """The key of the stream ``name`` below ``key`` (traceable, vmappable)."""
    return jax.random.fold_in(key, name_id(name))


def named_keys(key: jax.Array, *names: str) -> tuple[jax.Array, ...]:
    """One key per name; names must be distinct."""
    if len(set(names)) != len(names):
        raise ValueError(f"repeated stream names in {names}")
    return tuple(named_key(key, n) for n in names)


def fold_in(key: jax.Array, data: int) -> jax.Array:
    """``jax.random.fold_in(key, data)`` for a host int, moved to the device explicitly (so
    it runs under ``jax.transfer_guard("disallow")``); the same key."""
    return jax.random.fold_in(key, jax.device_put(np.uint32(data)))
