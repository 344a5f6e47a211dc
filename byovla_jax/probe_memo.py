"""The probe memo: a batched probe call whose inputs all equal an earlier one's returns its Deltas.

    with reuse_identical_probes() as memo:     # the kitchenette evaluation's methods probe
        ...                                    # the same first frames with the same keys
    memo.hits, memo.calls

The same program on the same inputs computes the same bits, so a repeated call (the sampler
and its params, the keys, the frames, the masks, the config) need not run again.
``batched.run_probe_batch`` consults ``active()`` for every call of two or more frames.
"""

from __future__ import annotations

import contextlib
import hashlib
import threading
from typing import Any

import jax
import numpy as np

#: Params of at most this many elements are compared by value: ``batched.split_params``
#: shares such a leaf when it is equal for every frame, and the memo keys it by value.
SMALL_LEAF = 1 << 16


class ProbeMemo:
    """Deltas of the batched probe calls made so far, by their inputs. Thread-safe; holds the
    shared params it keyed by identity (so their ids are not reused)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._deltas: dict[tuple, np.ndarray] = {}
        self._held: list[Any] = []  # keeps the ids in the keys from being reused
        self.hits = self.calls = 0

    @staticmethod
    def key(statics, shared, device_arrays, *host_arrays) -> tuple:
        """The call's static arguments, its large shared params (the weights) by identity and
        a digest of every other input: the small shared params (an instruction's tokens,
        rebuilt when the policy's per-instruction cache turns over), the keys and stacked
        params (fetched explicitly to hash them), the frames and masks."""
        large = [x for x in shared if np.size(x) > SMALL_LEAF]
        small = [x for x in shared if np.size(x) <= SMALL_LEAF]
        digest = hashlib.sha1()
        for a in (*jax.device_get((*small, *device_arrays)), *host_arrays):
            a = np.ascontiguousarray(a)
            digest.update(f"{a.dtype}{a.shape}".encode())
            digest.update(a.tobytes())
        return (*statics, tuple(id(x) for x in large), digest.hexdigest())

    def get(self, key) -> np.ndarray | None:
        """A copy of the Deltas f32[F, Rp] stored under ``key``, or None (counts the call)."""
        with self._lock:
            self.calls += 1
            found = self._deltas.get(key)
            self.hits += found is not None
            return None if found is None else found.copy()

    def put(self, key, deltas: np.ndarray, shared) -> None:
        """Stores a copy of ``deltas`` under ``key`` and holds ``shared`` (keyed by id)."""
        with self._lock:
            self._deltas[key] = deltas.copy()
            self._held.append(shared)


_MEMO: ProbeMemo | None = None


def active() -> ProbeMemo | None:
    """The memo of the open ``reuse_identical_probes`` block, or None outside one."""
    return _MEMO


@contextlib.contextmanager
def reuse_identical_probes():
    """Within the block, a batched probe call (``run_probe_batch`` of two or more frames)
    whose inputs all equal an earlier call's (the sampler and its params, the keys, the
    frames, the masks, the config) returns that call's Deltas without calling the policy:
    the same program on the same inputs computes the same bits. Yields the memo (``hits``,
    ``calls``). The kitchenette evaluation runs inside it, since its methods probe the same
    first frames of the same paired trials with the same keys. Not reentrant."""
    global _MEMO
    if _MEMO is not None:
        raise RuntimeError("reuse_identical_probes is already open")
    _MEMO = ProbeMemo()
    try:
        yield _MEMO
    finally:
        _MEMO = None
