"""Many frames at once: the probe and the act over frames of different episodes, one call each.

    run_probe_batch(policy, keys, images, regions, instructions, config) -> [ProbeResult]
        every frame's R_f + 1 probe rows (padded to one bucket Rp) in ONE jitted call of the
        policy's pure sampler, vmapped over the frames; frame f gets its own key (common
        random numbers within a frame, as ``probe.run_probe``), its own instruction
    sample_rows(policy, keys, images, instructions, K) -> f32[B, K, T, A]
        one sampler call for B frames, row b with its own key and instruction
    frame_params(policy, keys, instructions, K) -> FrameParams
        the sampler inputs of B frames in row order, for another program vmapped over
        frames (the removal analysis' counterfactual rows)

Frames with different instructions share a call: ``split_params`` passes the sampler's
params leaves that are the same for every frame once and stacks the others (the
instruction's tokens), so the weights are not copied per frame. The number of frames is
padded up to a bucket (``probe.bucket_size``) with copies of the last one (their results
are dropped), so a batch that shrinks as episodes end does not compile again for every
size. A policy without a pure sampler (torch) is called frame by frame, and a single frame
goes through ``probe.run_probe`` / ``policy.sample_actions`` themselves, so one episode's
step computes exactly what the per-episode code does.

Each frame's result equals its single-frame call (``probe.run_probe``,
``policy.sample_actions``) up to float rounding: the frames are independent rows of one
vmapped program (XLA may round a row by its place in the batch, about 1e-6 on Deltas).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import threading
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import probe, xla
from byovla_jax.policies.base import Policy, PureSampler
from byovla_jax.types import Region
from byovla_jax.validate import check_instruction, check_regions

SplitParams = tuple[Any, tuple[Any, ...], tuple[Any, ...], tuple[bool, ...]]
# Params of at most this many elements are compared by value: ``split_params`` shares such
# a leaf when it is equal for every frame, and the probe memo keys it by value.
_SMALL_LEAF = 1 << 16
_DEFAULT_PROBE = probe.ProbeConfig()


def split_params(
    params_list: Sequence[Any], always_stack: frozenset[int] = frozenset()
) -> SplitParams:
    """(treedef, shared leaves, stacked leaves, per-leaf "is stacked") of per-frame params.

    A leaf is shared when it is the same object for every frame, or a small array equal
    for every frame; otherwise (and for leaf indices in ``always_stack``) it is stacked.
    """
    flat = [jax.tree_util.tree_flatten(p) for p in params_list]
    treedef = flat[0][1]
    for _, td in flat[1:]:
        if td != treedef:
            raise ValueError("the policy's sampler params differ in structure between frames")
    shared, stacked, is_stacked = [], [], []
    for i, leaf0 in enumerate(flat[0][0]):
        leaves = [f[0][i] for f in flat]
        if i not in always_stack and _same(leaves):
            shared.append(leaf0)
            is_stacked.append(False)
        else:
            stacked.append(jnp.stack(jax.device_put(leaves)))  # host leaves cross explicitly
            is_stacked.append(True)
    return treedef, tuple(shared), tuple(stacked), tuple(is_stacked)


def _same(leaves: Sequence[Any]) -> bool:
    first = leaves[0]
    if all(x is first for x in leaves):
        return True
    return all(
        np.shape(x) == np.shape(first)
        and np.size(x) <= _SMALL_LEAF
        and np.array_equal(jax.device_get(x), jax.device_get(first))
        for x in leaves
    )


def merge_params(treedef, shared, stacked_row, is_stacked):
    """One frame's params from the shared leaves and that frame's row of the stacked ones."""
    it_shared, it_stacked = iter(shared), iter(stacked_row)
    leaves = [next(it_stacked) if s else next(it_shared) for s in is_stacked]
    return jax.tree_util.tree_unflatten(treedef, leaves)


@functools.partial(xla.jit, static_argnames=("fn", "config", "treedef", "is_stacked"))
def probe_deltas_frames(
    fn, shared, stacked, keys, images, masks, is_object, *, config, treedef, is_stacked
):
    """f32[F, Rp] Deltas of F frames: ``probe.probe_deltas`` vmapped over the frames (their
    sharding, if any, follows the inputs')."""

    def one(stacked_f, key, image, m, obj):
        params = merge_params(treedef, shared, stacked_f, is_stacked)
        return probe.probe_deltas(fn, params, key, image, m, obj, config=config)  # [Rp]

    return jax.vmap(one)(stacked, keys, images, masks, is_object)


def check_same_length(**sequences: Sequence) -> int:
    """The common length (>= 1) of ``sequences``, or ValueError naming each one's length."""
    lengths = {name: len(s) for name, s in sequences.items()}
    if len(set(lengths.values())) != 1 or 0 in lengths.values():
        got = ", ".join(f"{name} {n}" for name, n in lengths.items())
        raise ValueError(f"{', '.join(lengths)} must be as many (>= 1), got {got}")
    return next(iter(lengths.values()))


def _frame_order(n: int, buckets) -> list[int]:
    """Indices of the frames of a padded batch: 0..n-1, then copies of the last frame."""
    return list(range(n)) + [n - 1] * (probe.bucket_size(n, buckets) - n)


def _samplers(policy: Policy, instructions: Sequence[str], num_samples: int):
    samplers = [policy.pure_sampler(i, num_samples) for i in instructions]
    if any(s is None for s in samplers) or len({id(s.fn) for s in samplers}) > 1:
        return None
    for s in samplers:
        if s.num_samples != num_samples:
            raise ValueError(
                f"policy's pure sampler draws {s.num_samples} samples, asked for {num_samples}"
            )
    return samplers


def _stack_masks(prepared, order, rp: int):
    h, w = prepared[0][0].shape[:2]
    masks = np.zeros((len(order), rp, h, w), bool)
    is_object = np.zeros((len(order), rp), bool)
    for j, i in enumerate(order):
        _, m, o = prepared[i]
        masks[j, : m.shape[0]], is_object[j, : o.shape[0]] = m, o
    return masks, is_object


def run_probe_batch(
    policy: Policy,
    keys: Sequence[jax.Array],
    images: Sequence[np.ndarray],
    regions: Sequence[Sequence[Region]],
    instructions: Sequence[str],
    config: probe.ProbeConfig = _DEFAULT_PROBE,
) -> list[probe.ProbeResult]:
    """``probe.run_probe`` of every frame f (key, image, regions, instruction f), the frames
    of one shape in one jitted call; see the module docstring. Raises ValueError on
    malformed input, as ``run_probe`` does."""
    n = check_same_length(keys=keys, images=images, regions=regions, instructions=instructions)
    for text in instructions:
        check_instruction(text)
    if config.group:  # each frame's group rows after its members, split off after the call
        groups = [probe.group_regions(check_regions(list(r), np.shape(img)))
                  for r, img in zip(regions, images, strict=True)]  # fmt: skip
        plain = dataclasses.replace(config, group=False)
        with_groups = [[*r, *g] for r, g in zip(regions, groups, strict=True)]
        results = run_probe_batch(policy, keys, images, with_groups, instructions, plain)
        for result, g in zip(results, groups, strict=True):
            result.deltas, result.group_deltas = probe.split_group_deltas(result.deltas, g)
        return results
    one_size = len({np.shape(img) for img in images}) == 1
    samplers = _samplers(policy, instructions, config.samples_per_row) if n > 1 else None
    if samplers is None or not one_size:  # one frame, a host policy, or frames of two sizes
        return [
            probe.run_probe(policy, k, img, r, text, config)
            for k, img, r, text in zip(keys, images, regions, instructions, strict=True)
        ]
    prepared = [probe.prepare_masks(img, r, config) for img, r in zip(images, regions, strict=True)]
    return _jax_probe(samplers, keys, prepared, [len(r) for r in regions], config)


def _jax_probe(samplers: Sequence[PureSampler], keys, prepared, counts, config):
    order = _frame_order(len(prepared), config.buckets)
    rp = max(p[1].shape[0] for p in prepared)  # every frame's own bucket fits in the largest
    masks, is_object = _stack_masks(prepared, order, rp)
    images = np.stack([prepared[i][0] for i in order])
    treedef, shared, stacked, is_stacked, keys = _in_order(samplers, keys, order)
    statics = (samplers[0].fn, config, treedef, is_stacked)
    memo, key = _MEMO, None
    if memo is not None:
        key = memo.key(
            statics, shared, (jax.random.key_data(keys), *stacked), images, masks, is_object
        )
        deltas = memo.get(key)
    if key is None or deltas is None:
        inputs = jax.device_put((images, masks, is_object))  # explicitly
        deltas = probe_deltas_frames(
            samplers[0].fn,
            shared,
            stacked,
            keys,
            *inputs,
            config=config,
            treedef=treedef,
            is_stacked=is_stacked,
        )
        deltas = np.asarray(jax.device_get(deltas), np.float32)
        if memo is not None:
            memo.put(key, deltas, shared)
    return [
        probe.ProbeResult(deltas[f, :num], config.rows(rp), rp, True)
        for f, num in enumerate(counts)
    ]


class _ProbeMemo:
    """Deltas of the batched probe calls made so far, by their inputs
    (``reuse_identical_probes``). Thread-safe; holds the shared params it keyed by identity."""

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
        large = [x for x in shared if np.size(x) > _SMALL_LEAF]
        small = [x for x in shared if np.size(x) <= _SMALL_LEAF]
        digest = hashlib.sha1()
        for a in (*jax.device_get((*small, *device_arrays)), *host_arrays):
            a = np.ascontiguousarray(a)
            digest.update(f"{a.dtype}{a.shape}".encode())
            digest.update(a.tobytes())
        return (*statics, tuple(id(x) for x in large), digest.hexdigest())

    def get(self, key) -> np.ndarray | None:
        with self._lock:
            self.calls += 1
            found = self._deltas.get(key)
            self.hits += found is not None
            return None if found is None else found.copy()

    def put(self, key, deltas: np.ndarray, shared) -> None:
        with self._lock:
            self._deltas[key] = deltas.copy()
            self._held.append(shared)


_MEMO: _ProbeMemo | None = None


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
    _MEMO = _ProbeMemo()
    try:
        yield _MEMO
    finally:
        _MEMO = None


def _in_order(samplers: Sequence[PureSampler], keys, order):
    """(treedef, shared, stacked, is_stacked) of the frames' params and their keys stacked,
    both in the batch's row order (``order``: frame indices, padding repeats one)."""
    split = split_params([samplers[i].params for i in order])
    return (*split, jnp.stack([keys[i] for i in order]))


@dataclasses.dataclass(frozen=True)
class FrameParams:
    """A batch of frames' sampler inputs in row order, for a program vmapped over frames
    (``merge_params(treedef, shared, stacked[f], is_stacked)`` is frame f's params)."""

    fn: Any  # the policy's pure sampler (static)
    treedef: Any
    shared: tuple[Any, ...]
    stacked: tuple[Any, ...]
    is_stacked: tuple[bool, ...]
    keys: jax.Array  # [F_padded] row keys
    order: list[int]  # frame index of each row (padding repeats the last frame)


def frame_params(
    policy: Policy,
    keys: Sequence[jax.Array],
    instructions: Sequence[str],
    num_samples: int,
    buckets: Sequence[int] | None = probe.DEFAULT_BUCKETS,
) -> FrameParams | None:
    """Frame f's key and its instruction's sampler params, stacked in row order (the frame
    count padded up to a bucket of ``buckets``); None for a policy without a pure sampler."""
    n = check_same_length(keys=keys, instructions=instructions)
    samplers = _samplers(policy, instructions, num_samples)
    if samplers is None:
        return None
    order = _frame_order(n, buckets)
    treedef, shared, stacked, is_stacked, row_keys = _in_order(samplers, keys, order)
    return FrameParams(samplers[0].fn, treedef, shared, stacked, is_stacked, row_keys, order)


@functools.partial(xla.jit, static_argnames=("fn", "treedef", "is_stacked"))
def _sample_rows(fn, shared, stacked, keys, images, *, treedef, is_stacked):
    def one(stacked_b, key, image):
        params = merge_params(treedef, shared, stacked_b, is_stacked)
        return fn(params, key, image[None])[0]  # [K, T, A]

    return jax.vmap(one)(stacked, keys, images)


def sample_rows(
    policy: Policy,
    keys: Sequence[jax.Array],
    images: np.ndarray,
    instructions: Sequence[str],
    num_samples: int,
    buckets: Sequence[int] | None = probe.DEFAULT_BUCKETS,
) -> np.ndarray:
    """f32[B, K, T, A]: row b is ``policy.sample_actions(keys[b], images[b][None],
    instructions[b], K)[0]``, all rows in one call of a JAX policy's sampler (B padded up to
    a bucket of ``buckets``; None: exactly B rows)."""
    n = check_same_length(keys=keys, images=images, instructions=instructions)
    batch = frame_params(policy, keys, instructions, num_samples, buckets) if n > 1 else None
    if batch is None:
        rows = [
            jax.device_get(policy.sample_actions(k, img[None], text, num_samples))[0]
            for k, img, text in zip(keys, images, instructions, strict=True)
        ]
        return np.stack([np.asarray(r) for r in rows])
    actions = _sample_rows(
        batch.fn,
        batch.shared,
        batch.stacked,
        batch.keys,
        jax.device_put(np.stack([images[i] for i in batch.order])),  # the frames cross explicitly
        treedef=batch.treedef,
        is_stacked=batch.is_stacked,
    )
    return np.asarray(jax.device_get(actions))[:n]
