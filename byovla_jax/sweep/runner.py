"""Offline sensitivity sweeps: Delta (Eq. 1) for every selected frame x region of a dataset.

Data flow:

    RLDS episodes --select frames (first / all / every N / listed steps)--> Frame
      --localizer (grid cells, VLM + segmentation, regions the source attached)--> regions
      --batch of F frames, regions padded to a common bucket Rp--> [F, Rp, H, W] masks
      --ONE jitted step, frames sharded over a named Mesh("items") of the local devices:
          per frame (vmapped): perturb_regions -> policy sampler -> Eq. 1   => [F, Rp] Deltas
      --> one row per frame x region appended to a JSONL results file

The per-frame computation is the probe's (``byovla_jax.probe``): perturbation, one policy
call of Rp + 1 rows with common random numbers, Eq. 1. Frame (episode e, step s) is probed
with key ``fold_in(fold_in(key(seed), e), s)``, so its Deltas do not depend on the batch it
lands in, on the number of devices, or on whether the sweep was resumed, and they equal
``probe.sensitivity(policy, that key, frame, regions, instruction, probe_config)``.

Frames with different instructions share a batch: the policy's pure-sampler params of the
frames are compared leaf by leaf, leaves that are the same for all (the weights) are passed
once and replicated, leaves that differ (the instruction tokens) are stacked per frame and
sharded with the frames.

Frame sources are chosen by name (``config.source``; see ``frames.py``: "rlds", "kitchenette").
Every frame is localized by the localizer the config names (``config.localizer``, built with
``runs.components.build_localizer``). A source that knows the true regions of its frames (the
kitchenette's oracle masks) attaches them to the frame (``types.annotate(image,
regions=...)``); the ``"client_regions"`` localizer reads them back.

Resuming: rows already in the results file (same dataset, episode, step, region and config
hash) are not recomputed; a frame whose rows are all present is skipped.

Multi-host: with ``distributed.enabled`` the process calls ``jax.distributed.initialize``,
takes every ``process_count``-th episode, shards over its local devices and writes its own
results file (suffix ``.p{index}-of-{count}``); concatenating the files gives the sweep.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import os
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from tqdm.auto import tqdm

from byovla_jax import probe, xla
from byovla_jax.factory import create_policy
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy, PureSampler
from byovla_jax.runs.components import build_localizer
from byovla_jax.sweep.frames import FRAME_SOURCES, Frame
from byovla_jax.sweep.results import ResultsFile, RowKey, row_key
from byovla_jax.types import Region
from byovla_jax.validate import check_regions, unique_region_names

AXIS = "items"
# Config fields that change how fast a sweep runs or where it writes, not its rows.
_NOT_HASHED = (
    "results_path", "batch_frames", "num_devices", "max_frames", "distributed", "progress"
)


def probe_config(config: ml_collections.ConfigDict) -> probe.ProbeConfig:
    """The sweep's ``ProbeConfig`` (``config.probe``)."""
    return probe.ProbeConfig.from_dict(config.probe)


def config_hash(config: ml_collections.ConfigDict) -> str:
    """12 hex digits identifying everything that determines the rows (not speed or paths)."""
    d = config.to_dict()
    for k in _NOT_HASHED:
        d.pop(k, None)
    blob = json.dumps(d, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def frame_key(seed: int, episode: int, step: int) -> jax.Array:
    """The probe key of a frame: independent of batching, devices and resumption."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), episode), step)


def local_mesh(num_devices: int = 0) -> Mesh:
    """A 1-D named mesh over this process's devices (data parallel over work items).

    Args:
      num_devices: use the first this many local devices (0: all).
    """
    devices = jax.local_devices()
    if num_devices:
        if not 1 <= num_devices <= len(devices):
            raise ValueError(f"num_devices must be in [1, {len(devices)}], got {num_devices}")
        devices = devices[:num_devices]
    return Mesh(np.asarray(devices), (AXIS,))


# ----------------------------------------------------------------------------- batched step


def _split_params(
    params_list: Sequence[Any], always_stack: frozenset[int] = frozenset()
) -> tuple[Any, tuple[Any, ...], tuple[Any, ...], tuple[bool, ...]]:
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
        same = i not in always_stack and (
            all(x is leaf0 for x in leaves)
            or all(
                np.shape(x) == np.shape(leaf0)
                and np.size(x) <= 1 << 16
                and np.array_equal(x, leaf0)
                for x in leaves
            )
        )
        if same:
            shared.append(leaf0)
            is_stacked.append(False)
        else:
            stacked.append(jnp.stack([jnp.asarray(x) for x in leaves]))
            is_stacked.append(True)
    return treedef, tuple(shared), tuple(stacked), tuple(is_stacked)


@functools.partial(xla.jit, static_argnames=("fn", "config", "treedef", "is_stacked"))
def _sweep_step(
    fn, shared, stacked, keys, images, masks, is_object, *, config, treedef, is_stacked
):
    """f32[F, Rp] Deltas for F frames; the frame axis is sharded by the inputs' sharding."""

    def one(stacked_f, key, image, m, obj):
        it_shared, it_stacked = iter(shared), iter(stacked_f)
        leaves = [next(it_stacked) if s else next(it_shared) for s in is_stacked]
        params = jax.tree_util.tree_unflatten(treedef, leaves)
        return probe.probe_deltas(fn, params, key, image, m, obj, config=config)  # [Rp]

    return jax.vmap(one)(stacked, keys, images, masks, is_object)


@dataclasses.dataclass
class _Work:
    """A frame to probe and its checked, uniquely named regions."""

    frame: Frame
    regions: list[Region]


class BatchProber:
    """Computes Deltas for batches of frames, sharded over a mesh (host loop for non-JAX)."""

    def __init__(
        self, policy: Policy, config: probe.ProbeConfig, seed: int, mesh: Mesh, batch_size: int = 0
    ):
        self.policy, self.config, self.seed, self.mesh = policy, config, seed, mesh
        self.batch_size = batch_size  # pad every batch to this many frames (0: to the devices)
        self.items = NamedSharding(mesh, PartitionSpec(AXIS))
        self.replicated = NamedSharding(mesh, PartitionSpec())
        self._samplers: dict[str, PureSampler | None] = {}
        # Leaves once found to differ between frames stay stacked: one compiled step.
        self._always_stack: frozenset[int] = frozenset()

    def _sampler(self, instruction: str) -> PureSampler | None:
        if instruction not in self._samplers:
            s = self.policy.pure_sampler(instruction, self.config.samples_per_row)
            if s is not None and s.num_samples != self.config.samples_per_row:
                raise ValueError(
                    f"the policy's pure sampler draws {s.num_samples} samples, "
                    f"the probe asked for {self.config.samples_per_row}"
                )
            self._samplers[instruction] = s
        return self._samplers[instruction]

    def deltas(self, work: Sequence[_Work]) -> list[np.ndarray]:
        """f32[R_f] per frame, in order."""
        samplers = [self._sampler(w.frame.instruction) for w in work]
        if any(s is None for s in samplers):
            return [
                probe.sensitivity(
                    self.policy,
                    frame_key(self.seed, w.frame.episode, w.frame.step),
                    np.asarray(w.frame.image),
                    w.regions,
                    w.frame.instruction,
                    self.config,
                )
                for w in work
            ]
        by_fn: dict[int, list[int]] = {}
        for i, s in enumerate(samplers):
            by_fn.setdefault(id(s.fn), []).append(i)
        out: list[np.ndarray | None] = [None] * len(work)
        for idx in by_fn.values():
            for i, d in zip(
                idx,
                self._jax_deltas([work[i] for i in idx], [samplers[i] for i in idx]),
                strict=True,
            ):
                out[i] = d
        return out  # type: ignore[return-value]

    def _jax_deltas(
        self, work: Sequence[_Work], samplers: Sequence[PureSampler]
    ) -> list[np.ndarray]:
        n_dev = self.mesh.devices.size
        n = len(work)
        # Always the full batch: one compilation for the whole sweep.
        padded_n = max(-(-n // n_dev) * n_dev, self.batch_size)
        order = list(range(n)) + [n - 1] * (padded_n - n)  # pad with copies of the last frame
        shapes = {w.frame.image.shape for w in work}
        if len(shapes) > 1:
            raise ValueError(f"frames of one batch differ in shape: {sorted(shapes)}")
        rp = probe.bucket_size(max(len(w.regions) for w in work), self.config.buckets)
        h, w_ = work[0].frame.image.shape[:2]
        masks = np.zeros((padded_n, rp, h, w_), bool)
        is_object = np.zeros((padded_n, rp), bool)
        for j, i in enumerate(order):
            regs = work[i].regions
            masks[j, : len(regs)] = np.stack([r.mask for r in regs])
            is_object[j, : len(regs)] = [r.kind == "object" for r in regs]
        images = np.stack([np.asarray(work[i].frame.image) for i in order])
        keys = jax.vmap(lambda e, s: frame_key(self.seed, e, s))(
            jnp.asarray([work[i].frame.episode for i in order]),
            jnp.asarray([work[i].frame.step for i in order]),
        )
        treedef, shared, stacked, is_stacked = _split_params(
            [samplers[i].params for i in order], self._always_stack
        )
        self._always_stack |= {i for i, st in enumerate(is_stacked) if st}
        put = functools.partial(jax.device_put, device=self.items)
        deltas = _sweep_step(
            samplers[0].fn,
            jax.device_put(shared, self.replicated),
            tuple(put(x) for x in stacked),
            put(keys),
            put(images),
            put(masks),
            put(is_object),
            config=self.config,
            treedef=treedef,
            is_stacked=is_stacked,
        )
        deltas = np.asarray(jax.device_get(deltas), np.float32)  # [padded_n, Rp]
        return [deltas[i, : len(work[i].regions)] for i in range(n)]


# ----------------------------------------------------------------------------- the sweep


def _out_path(config, process_index: int, process_count: int) -> str:
    path = config.results_path
    if process_count > 1:
        path = f"{path}.p{process_index}-of-{process_count}"
    return path


def maybe_initialize_distributed(config: ml_collections.ConfigDict) -> None:
    """``jax.distributed.initialize`` from the config, when enabled (before any JAX work)."""
    d = config.distributed
    if not d.enabled:
        return
    kwargs: dict[str, Any] = {}
    if d.coordinator_address:
        kwargs = dict(
            coordinator_address=d.coordinator_address,
            num_processes=int(d.num_processes),
            process_id=int(d.process_id),
        )
    jax.distributed.initialize(**kwargs)


def run_sweep(
    config: ml_collections.ConfigDict,
    *,
    policy: Policy | None = None,
    localizer: Localizer | None = None,
) -> dict[str, Any]:
    """Runs (or resumes) a sweep; returns a summary. Rows go to ``config.results_path``.

    Args:
      config: see ``experiments/configs/sensitivity_sweep.py``.
      policy, localizer: already built objects to use instead of building them from the
        config (notebooks, repeated sweeps in one process: a policy's compiled probe is
        reused). The rows still record ``config.policy.name`` and the config hash.

    Returns:
      {"path", "config_hash", "rows_written", "frames_computed", "frames_skipped",
       "devices", "seconds", "frames_per_second"}
    """
    _check_config(config)
    maybe_initialize_distributed(config)
    policy = _policy(config, policy)
    if localizer is None:
        localizer = _localizer(config)
    name, total_episodes, frames = FRAME_SOURCES.get(config.source)(
        config, shard_index=jax.process_index(), num_shards=jax.process_count()
    )
    total = total_episodes if config.frames == "first" else None
    bar = tqdm(total=total, unit="frame", desc=f"sweep {name}", disable=not config.progress)
    sweep = _Sweep(config, policy, localizer, bar)
    t0 = time.perf_counter()
    work = itertools.islice(sweep.work(frames), int(config.max_frames) or None)
    for batch in _batches(work, sweep.batch):
        sweep.write(batch)
    bar.close()
    return sweep.summary(time.perf_counter() - t0)


def _check_config(config: ml_collections.ConfigDict) -> None:
    if int(config.batch_frames) < 1:
        raise ValueError(f"batch_frames must be >= 1, got {config.batch_frames}")
    if int(config.max_frames) < 0:
        raise ValueError(f"max_frames must be >= 0 (0: no limit), got {config.max_frames}")
    if config.localizer.name == "source":
        raise ValueError(
            "there is no localizer 'source': frame sources attach the regions they know to "
            "each frame (types.annotate(image, regions=...)); set localizer.name = "
            "'client_regions' to probe those"
        )


def _policy(config: ml_collections.ConfigDict, policy: Policy | None) -> Policy:
    if policy is None:
        p = config.policy
        policy = create_policy(p.name, p.path, **p.options.to_dict()).policy
    return policy


def _localizer(config: ml_collections.ConfigDict) -> Localizer:
    return build_localizer(config.localizer.name, config.localizer.options.to_dict())


def _batches(work: Iterable[_Work], size: int) -> Iterator[list[_Work]]:
    """``work`` in lists of ``size`` items (the last may be shorter), each yielded when full."""
    batch: list[_Work] = []
    for w in work:
        batch.append(w)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


class _Sweep:
    """One process's share of a sweep: its prober, localizer, results file and counters."""

    def __init__(
        self,
        config: ml_collections.ConfigDict,
        policy: Policy,
        localizer: Localizer,
        bar: tqdm,
    ):
        self.config, self.localizer, self.bar = config, localizer, bar
        self.chash = config_hash(config)
        self.mesh = local_mesh(int(config.num_devices))
        self.batch = int(config.batch_frames) * self.mesh.devices.size
        self.prober = BatchProber(
            policy, probe_config(config), int(config.seed), self.mesh, self.batch
        )
        self.path = _out_path(config, jax.process_index(), jax.process_count())
        self.results = ResultsFile(self.path)  # reads the rows already done (resume)
        self.stats = dict(rows_written=0, frames_computed=0, frames_skipped=0)

    def work(self, frames: Iterable[Frame]) -> Iterator[_Work]:
        """The frames with their regions, less those with no regions or all rows done."""
        episode = None
        for frame in frames:
            if frame.episode != episode:  # localizers keep per-episode state (VLM names)
                self.localizer.reset()
                episode = frame.episode
            regions = self._localize(frame)
            if not regions or all(k in self.results.done for k in self._keys(frame, regions)):
                self.stats["frames_skipped"] += 1
                self.bar.update(1)
                continue
            yield _Work(frame, regions)

    def _localize(self, frame: Frame) -> list[Region]:
        try:
            found = self.localizer.localize(frame.image, frame.instruction)
        except ValueError as e:
            e.add_note(
                f"(sweep frame: source {self.config.source!r}, episode {frame.episode}, "
                f"step {frame.step})"
            )
            raise
        return unique_region_names(check_regions(found, frame.image.shape))

    def _keys(self, frame: Frame, regions: Sequence[Region]) -> list[RowKey]:
        return [
            row_key(
                dict(
                    dataset=frame.dataset,
                    episode=frame.episode,
                    step=frame.step,
                    region=r.name,
                    kind=r.kind,
                    config_hash=self.chash,
                )
            )
            for r in regions
        ]

    def _row(self, frame: Frame, region: Region, delta: float) -> dict[str, Any]:
        return dict(
            dataset=frame.dataset,
            episode=frame.episode,
            step=frame.step,
            region=region.name,
            kind=region.kind,
            delta=delta,
            policy=self.config.policy.name,
            config_hash=self.chash,
            instruction=frame.instruction,
            area=region.area,
        )

    def write(self, batch: Sequence[_Work]) -> None:
        """Probes a batch of frames and appends their rows."""
        rows = [
            self._row(w.frame, region, float(delta))
            for w, deltas in zip(batch, self.prober.deltas(batch), strict=True)
            for region, delta in zip(w.regions, deltas, strict=True)
        ]
        self.stats["rows_written"] += self.results.append(rows)
        self.stats["frames_computed"] += len(batch)
        self.bar.update(len(batch))

    def summary(self, seconds: float) -> dict[str, Any]:
        computed = self.stats["frames_computed"]
        return dict(
            path=os.path.abspath(self.path),
            config_hash=self.chash,
            devices=int(self.mesh.devices.size),
            seconds=seconds,
            frames_per_second=computed / seconds if seconds > 0 else 0.0,
            **self.stats,
        )
