"""Many frames at once: the one probe driver and the one row sampler of the package.

    run_probe_batch(policy, keys, images, regions, instructions, config) -> [ProbeResult]
        the probe of every frame f (key, image, regions, instruction f); ``probe.run_probe``
        is its call of one frame. Frames of one size whose policy rows can run as one call
        (``one_call``) run as ONE jitted call of the pure sampler vmapped over the frames,
        each frame's R_f + 1 rows padded to a common region bucket Rp
    sample_rows(policy, keys, images, instructions, K, buckets) -> f32[B, K, T, A]
        one sampler call for B frames, row b with its own key and instruction (the batched
        act, the server's raw batch, the kitchenette's episode batch)
    frame_params(policy, keys, instructions, K, buckets) -> FrameParams
        the sampler inputs of B frames in row order, for a program vmapped over frames
    rows_deltas_batch(policy, keys, rows, instructions, config) -> f32[F, N - 1]
        Eq. 1 of each frame's given rows (the removal analysis' counterfactual frames)

How a batch runs: ``pure_samplers`` fetches every row's sampler (and checks its sample count,
``validate.check_sample_count``), ``one_call`` decides whether the rows can share one vmapped
call (each has a pure sampler, all share one ``fn``), ``padding`` pads the frame count (copies
of the last frame, their results dropped: a batch that shrinks as episodes end does not
compile again for every size), ``stack_params`` passes the params leaves that are the same
for every frame once and stacks the others (an instruction's tokens), so the weights are not
copied per frame, and ``over_frames`` is the one vmapped program over frames, with the
per-frame body (the probe, one row's sample, the given rows' Eq. 1) as a static argument.

A policy without a pure sampler (torch) is called frame by frame. A single frame runs the
unvmapped programs (``probe_program.probe_deltas``, ``policy.sample_actions``), so one
episode's step computes exactly what the per-episode code does; ``sample_rows(...,
vmap_single=True)`` runs one row through the vmapped program instead (the server and the
episode batch, whose row's program never depends on how many rows came).

Each frame's result equals its single-frame call up to float rounding: the frames are
independent rows of one vmapped program (XLA may round a row by its place in the batch,
about 1e-6 on Deltas).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Sharding

from byovla_jax import padding, probe_memo, xla
from byovla_jax.perturb import group_regions, split_group_deltas
from byovla_jax.policies.base import Policy, PureSampler
from byovla_jax.probe_memo import SMALL_LEAF
from byovla_jax.probe_memo import reuse_identical_probes as reuse_identical_probes
from byovla_jax.probe_program import (
    NOISE_FLOOR_REGIONS,
    ProbeConfig,
    ProbeResult,
    actions_deltas,
    check_actions,
    perturb_regions_jit,
    prepare_masks,
    probe_deltas,
    probe_keys,
    rows_deltas,
    subtract_noise_floor,
    with_empty_regions,
)
from byovla_jax.types import Region
from byovla_jax.validate import check_instruction, check_regions, check_sample_count

SplitParams = tuple[Any, tuple[Any, ...], tuple[Any, ...], tuple[bool, ...]]
Prepared = tuple[np.ndarray, np.ndarray, np.ndarray]  # prepare_masks: image, masks, is_object
_DEFAULT_PROBE = ProbeConfig()


def check_same_length(**sequences: Sequence) -> int:
    """The common length (>= 1) of ``sequences``, or ValueError naming each one's length."""
    lengths = {name: len(s) for name, s in sequences.items()}
    if len(set(lengths.values())) != 1 or 0 in lengths.values():
        got = ", ".join(f"{name} {n}" for name, n in lengths.items())
        raise ValueError(f"{', '.join(lengths)} must be as many (>= 1), got {got}")
    return next(iter(lengths.values()))


# ----------------------------------------------------------------------------- params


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
        and np.size(x) <= SMALL_LEAF
        and np.array_equal(jax.device_get(x), jax.device_get(first))
        for x in leaves
    )


def merge_params(treedef, shared, stacked_row, is_stacked):
    """One frame's params from the shared leaves and that frame's row of the stacked ones."""
    it_shared, it_stacked = iter(shared), iter(stacked_row)
    leaves = [next(it_stacked) if s else next(it_shared) for s in is_stacked]
    return jax.tree_util.tree_unflatten(treedef, leaves)


@dataclasses.dataclass(frozen=True)
class FrameParams:
    """A batch of frames' sampler inputs in row order, for a program vmapped over frames
    (``merge_params(treedef, shared, stacked[f], is_stacked)`` is row f's params)."""

    fn: Any  # the policy's pure sampler (static)
    treedef: Any
    shared: tuple[Any, ...]
    stacked: tuple[Any, ...]
    is_stacked: tuple[bool, ...]
    keys: jax.Array  # [F_padded] row keys
    order: list[int]  # frame index of each row (padding repeats the last frame)


def _keys_in_order(keys, order: list[int]) -> jax.Array:
    """key[F_padded]: ``keys[order[j]]`` for each row j (a key array is gathered once, its
    index crossing explicitly; a list of keys is stacked)."""
    if isinstance(keys, jax.Array):
        if order == list(range(keys.shape[0])):
            return keys
        return keys[jax.device_put(np.asarray(order, np.int32))]
    return jnp.stack([keys[i] for i in order])


def stack_params(
    samplers: Sequence[PureSampler], keys, order: list[int], always_stack=frozenset()
) -> FrameParams:
    """The frames' params and keys in row order (``order``: frame indices, padding repeats
    one); ``samplers[f]``, ``keys[f]`` (a list of keys or a key array) are frame f's."""
    split = split_params([samplers[i].params for i in order], always_stack)
    return FrameParams(samplers[0].fn, *split, _keys_in_order(keys, order), order)


# ----------------------------------------------------------------------------- batchability


def pure_samplers(
    policy: Policy, instructions: Sequence[str], num_samples: int
) -> list[PureSampler | None]:
    """Each row's pure sampler (None: the policy has none), each checked to draw
    ``num_samples`` samples per row (``validate.check_sample_count``)."""
    samplers = [policy.pure_sampler(text, num_samples) for text in instructions]
    for s in samplers:
        if s is not None:
            check_sample_count(s.num_samples, num_samples)
    return samplers


def one_call(samplers: Sequence[PureSampler | None]) -> bool:
    """Whether these rows can run as ONE vmapped call: every row has a pure sampler and all
    share one ``fn`` (the static program); the one decision every batched caller asks."""
    return all(s is not None for s in samplers) and len({id(s.fn) for s in samplers}) == 1


def frame_params(
    policy: Policy,
    keys: Sequence[jax.Array],
    instructions: Sequence[str],
    num_samples: int,
    buckets: Sequence[int] | padding.PadRule | None = padding.DEFAULT_BUCKETS,
) -> FrameParams | None:
    """Frame f's key and its instruction's sampler params, stacked in row order (the frame
    count padded by ``buckets``: a bucket tuple, a ``padding`` rule or None for exactly F
    rows); None when the rows cannot run as one call (``one_call``)."""
    n = check_same_length(keys=keys, instructions=instructions)
    samplers = pure_samplers(policy, instructions, num_samples)
    if not one_call(samplers):
        return None
    return stack_params(samplers, keys, padding.pad_order(n, padding.as_rule(buckets)(n)))


# ----------------------------------------------------------------------------- the program


@functools.partial(xla.jit, static_argnames=("body", "fn", "config", "treedef", "is_stacked"))
def over_frames(body, fn, shared, stacked, keys, rows, *, config, treedef, is_stacked):
    """``body(fn, params_f, keys[f], *rows_f, config)`` for every frame f, vmapped over the
    frames in ONE jitted call; ``rows`` is a tuple of arrays with the frames on axis 0 and
    ``params_f`` is ``merge_params`` of the shared leaves and frame f's stacked ones. The
    sharding of the result follows the inputs'."""

    def one(stacked_f, key, rows_f):
        params = merge_params(treedef, shared, stacked_f, is_stacked)
        return body(fn, params, key, *rows_f, config)

    return jax.vmap(one)(stacked, keys, rows)


def _probe_body(fn, params, key, image, masks, is_object, config):
    return probe_deltas(fn, params, key, image, masks, is_object, config=config)  # [Rp]


def _row_body(fn, params, key, image, config):
    return fn(params, key, image[None])[0]  # [K, T, A]


def _rows_deltas_body(fn, params, key, images, config):
    return rows_deltas(fn, params, key, images, config)  # [N - 1]


def _call(body, batch: FrameParams, rows: tuple, config, shardings=None):
    """``over_frames`` of ``batch`` and the host arrays ``rows`` (in row order), fetched
    back. ``shardings``: (replicated, over the rows) to place the inputs on a mesh (the
    sweep); None: the default device (the shared params live there already)."""
    shared, stacked, keys = batch.shared, batch.stacked, batch.keys
    if shardings is None:
        rows = jax.device_put(rows)  # the frames cross explicitly
    else:
        replicated, items = shardings
        put = functools.partial(jax.device_put, device=items)
        shared = jax.device_put(shared, replicated)
        stacked, keys, rows = tuple(put(x) for x in stacked), put(keys), tuple(map(put, rows))
    out = over_frames(
        body,
        batch.fn,
        shared,
        stacked,
        keys,
        rows,
        config=config,
        treedef=batch.treedef,
        is_stacked=batch.is_stacked,
    )
    return jax.device_get(out)


# ----------------------------------------------------------------------------- rows


def sample_rows(
    policy: Policy,
    keys: Sequence[jax.Array],
    images: np.ndarray,
    instructions: Sequence[str],
    num_samples: int,
    buckets: Sequence[int] | padding.PadRule | None = padding.DEFAULT_BUCKETS,
    *,
    vmap_single: bool = False,
) -> np.ndarray:
    """f32[B, K, T, A]: row b is ``policy.sample_actions(keys[b], images[b][None],
    instructions[b], K)[0]``, all rows in one call of a JAX policy's sampler.

    Args:
      keys: B keys (a list, or a key array [B]).
      images: uint8[B, H, W, 3].
      buckets: the padding of B (a bucket tuple, a ``padding`` rule, None: exactly B rows).
      vmap_single: one row runs the vmapped program too (else ``policy.sample_actions``).
    Rows that cannot share one call (``one_call``) are sampled one by one.
    """
    n = check_same_length(keys=keys, images=images, instructions=instructions)
    samplers = pure_samplers(policy, instructions, num_samples) if n > 1 or vmap_single else []
    if not samplers or not one_call(samplers):
        rows = [
            jax.device_get(policy.sample_actions(k, img[None], text, num_samples))[0]
            for k, img, text in zip(keys, images, instructions, strict=True)
        ]
        return np.stack([np.asarray(r) for r in rows])
    batch = stack_params(samplers, keys, padding.pad_order(n, padding.as_rule(buckets)(n)))
    images = np.stack([images[i] for i in batch.order])
    return np.asarray(_call(_row_body, batch, (images,), None))[:n]


def rows_deltas_batch(
    policy: Policy,
    keys: Sequence[jax.Array],
    rows: np.ndarray,
    instructions: Sequence[str],
    config: ProbeConfig,
) -> np.ndarray:
    """f32[F, N - 1]: ``probe_program.rows_deltas`` of each frame's given rows ``rows[f]``
    (uint8[N, H, W, 3], row 0 its original) with key ``keys[f]`` and instruction f, K =
    ``config.num_samples``, all frames in ONE vmapped call (F padded to ``config.buckets``).
    Raises ValueError for a policy whose rows cannot share a call (``one_call``)."""
    batch = frame_params(policy, keys, instructions, config.num_samples, config.buckets)
    if batch is None:
        raise ValueError("the frames' rows need a policy with one pure JAX sampler")
    deltas = _call(_rows_deltas_body, batch, (rows[batch.order],), config)
    return np.asarray(deltas)[: len(keys)]


# ----------------------------------------------------------------------------- the probe


def run_probe_batch(
    policy: Policy,
    keys: Sequence[jax.Array],
    images: Sequence[np.ndarray],
    regions: Sequence[Sequence[Region]],
    instructions: Sequence[str],
    config: ProbeConfig = _DEFAULT_PROBE,
) -> list[ProbeResult]:
    """The probe of every frame f (key, image uint8[H, W, 3], regions and instruction f):
    one ``ProbeResult`` per frame, its Deltas f32[R_f]; see the module docstring. Raises
    ValueError on malformed input (an instruction that is not a string with a non-blank
    character included) before the policy runs."""
    n = check_same_length(keys=keys, images=images, regions=regions, instructions=instructions)
    for text in instructions:
        check_instruction(text)
    if config.group:
        return _with_group_rows(policy, keys, images, regions, instructions, config)
    prepared = [prepare_masks(img, r, config) for img, r in zip(images, regions, strict=True)]
    counts = [len(r) for r in regions]
    samplers = pure_samplers(policy, instructions, config.samples_per_row)
    if n > 1 and len({p[0].shape for p in prepared}) == 1 and one_call(samplers):
        return _vmapped_probe(samplers, keys, prepared, counts, config)
    return [  # one frame, a host policy, frames of two sizes or of two sampler programs
        _frame_probe(policy, *frame, config)
        for frame in zip(samplers, keys, prepared, counts, instructions, strict=True)
    ]


def _with_group_rows(policy, keys, images, regions, instructions, config) -> list[ProbeResult]:
    """``config.group``: each frame's group rows (``perturb.group_regions``) probed after
    its members in the same call, then split off into ``ProbeResult.group_deltas``."""
    groups = [
        group_regions(check_regions(list(r), np.shape(img)))
        for r, img in zip(regions, images, strict=True)
    ]
    plain = dataclasses.replace(config, group=False)
    with_groups = [[*r, *g] for r, g in zip(regions, groups, strict=True)]
    results = run_probe_batch(policy, keys, images, with_groups, instructions, plain)
    for result, g in zip(results, groups, strict=True):
        result.deltas, result.group_deltas = split_group_deltas(result.deltas, g)
    return results


def _frame_probe(policy, sampler, key, prepared: Prepared, num, instruction, config):
    """One frame's probe: the unvmapped jitted program (``probe_deltas``) of its pure sampler,
    or for a host policy a jitted perturbation, one policy call and a jitted Eq. 1."""
    image, masks, is_object = prepared
    padded = masks.shape[0]
    if sampler is not None:
        # the frame and its masks cross to the device explicitly, the Deltas back
        inputs = jax.device_put((image, masks, is_object))
        deltas = jax.device_get(
            probe_deltas(sampler.fn, sampler.params, key, *inputs, config=config)
        )
        return ProbeResult(np.asarray(deltas, np.float32)[:num], config.rows(padded), padded, True)
    k_perturb, k_policy = probe_keys(key)
    floor = 0 if policy.shared_noise else NOISE_FLOOR_REGIONS
    masks, is_object = with_empty_regions(masks, is_object, num + floor)
    rows = config.rows(num + floor)
    perturbed = perturb_regions_jit(k_perturb, image, masks, is_object, config=config)
    images = np.asarray(perturbed)[:rows]  # [R + 1 (+ floor rows), H, W, 3]
    actions = np.asarray(
        policy.sample_actions(k_policy, images, instruction, config.samples_per_row)
    )
    check_actions(
        actions.shape, rows, config.samples_per_row, f"{type(policy).__name__}.sample_actions"
    )
    deltas = np.asarray(actions_deltas(jnp.asarray(actions, jnp.float32), config=config))
    deltas, noise_floor = subtract_noise_floor(deltas.astype(np.float32), num)
    return ProbeResult(deltas, rows, num, False, noise_floor=noise_floor)


def stack_frames(prepared: Sequence[Prepared], order: list[int]) -> Prepared:
    """The frames of ``prepare_masks`` in row order (``order``): images uint8[F, H, W, 3],
    masks bool[F, Rp, H, W] and is_object bool[F, Rp], Rp the largest frame's bucket (every
    frame's own bucket fits in it; the extra masks are empty)."""
    rp = max(p[1].shape[0] for p in prepared)
    h, w = prepared[0][0].shape[:2]
    masks = np.zeros((len(order), rp, h, w), bool)
    is_object = np.zeros((len(order), rp), bool)
    for j, i in enumerate(order):
        _, m, o = prepared[i]
        masks[j, : m.shape[0]], is_object[j, : o.shape[0]] = m, o
    images = np.stack([prepared[i][0] for i in order])
    return images, masks, is_object


def probe_frames(
    batch: FrameParams,
    frames: Prepared,
    config: ProbeConfig,
    shardings: tuple[Sharding, Sharding] | None = None,
) -> np.ndarray:
    """f32[F_padded, Rp] Deltas of the stacked frames (``stack_frames``, in ``batch``'s row
    order): ``probe_deltas`` of every frame in one vmapped call (``shardings``: see
    ``_call``)."""
    return np.asarray(_call(_probe_body, batch, tuple(frames), config, shardings), np.float32)


def _vmapped_probe(samplers, keys, prepared, counts, config) -> list[ProbeResult]:
    """Frames of one size in one call, the frame count padded to ``config.buckets``; a call
    the open probe memo has seen returns its Deltas (``probe_memo``)."""
    n = len(prepared)
    order = padding.pad_order(n, padding.bucket_size(n, config.buckets))
    frames = stack_frames(prepared, order)
    batch = stack_params(samplers, keys, order)
    memo, key, deltas = probe_memo.active(), None, None
    if memo is not None:
        statics = (batch.fn, config, batch.treedef, batch.is_stacked)
        device = (jax.random.key_data(batch.keys), *batch.stacked)
        key = memo.key(statics, batch.shared, device, *frames)
        deltas = memo.get(key)
    if deltas is None:
        deltas = probe_frames(batch, frames, config)
        if memo is not None:
            memo.put(key, deltas, batch.shared)
    rp = frames[1].shape[1]
    return [ProbeResult(deltas[f, :num], config.rows(rp), rp, True) for f, num in enumerate(counts)]
