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
The batched, sharded step (``BatchProber``, ``frame_key``, ``local_mesh``) is in
``batching.py``; this module selects, localizes and batches the frames, and writes the rows.

Frames with different instructions share a batch: the policy's pure-sampler params of the
frames are compared leaf by leaf, leaves that are the same for all (the weights) are passed
once and replicated, leaves that differ (the instruction tokens) are stacked per frame and
sharded with the frames.

Frame sources are chosen by name (``config.source``; see ``frames.py``: "rlds", "kitchenette").
Every frame is localized by the localizer the config names (``config.localizer``, built with
the config's ``RunSpec``, ``runs.components.run_spec``). A source that knows the true
regions of its frames (the kitchenette's oracle masks) attaches them to the frame
(``types.annotate(image, regions=...)``); the ``"client_regions"`` localizer reads them back.

Resuming: rows already in the results file (same dataset, episode, step, region and config
hash) are not recomputed; a frame whose rows are all present is skipped.

Multi-host: with ``distributed.enabled`` the process calls ``jax.distributed.initialize``
(bounded by ``distributed.initialization_timeout_s``), takes every ``process_count``-th
episode, shards over its local devices and writes its own results file (suffix
``.p{index}-of-{count}``); together the files hold the rows of a one-process sweep
(``calibrate_threshold.py`` reads them all from a glob or their folder).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import jax
import ml_collections
from tqdm.auto import tqdm

from byovla_jax import probe
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.runs.components import run_spec
from byovla_jax.sweep.batching import BatchProber, Work, local_mesh
from byovla_jax.sweep.frames import FRAME_SOURCES, Frame
from byovla_jax.sweep.results import ResultsFile, RowKey, row_key
from byovla_jax.types import Region
from byovla_jax.validate import check_regions, unique_region_names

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
    timeout = int(d.get("initialization_timeout_s", 300))
    if timeout < 1:
        raise ValueError(f"distributed.initialization_timeout_s must be >= 1, got {timeout}")
    jax.distributed.initialize(**kwargs, initialization_timeout=timeout)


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
    """``policy``, or the policy of the config's ``RunSpec`` when None."""
    if policy is None:
        policy = run_spec(config).create_policy().policy
    return policy


def _localizer(config: ml_collections.ConfigDict) -> Localizer:
    """A fresh localizer of the config's ``RunSpec``."""
    return run_spec(config).create_localizer()


def _batches(work: Iterable[Work], size: int) -> Iterator[list[Work]]:
    """``work`` in lists of ``size`` items (the last may be shorter), each yielded when full."""
    batch: list[Work] = []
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

    def work(self, frames: Iterable[Frame]) -> Iterator[Work]:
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
            yield Work(frame, regions)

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

    def write(self, batch: Sequence[Work]) -> None:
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
