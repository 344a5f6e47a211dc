"""The sweep's batched probe: Deltas for a batch of frames in one jitted step, sharded.

    frame_key     the probe key of a frame (episode e, step s): ``fold_in(fold_in(key(seed),
                  e), s)``, so a frame's Deltas do not depend on its batch or the devices
    local_mesh    a 1-D named mesh ("items") over this process's devices
    BatchProber   Deltas for batches of ``Work`` (a frame and its regions): frames sharded over
                  the mesh, regions padded to a common bucket, ONE jitted step per batch
                  (``batched.probe_deltas_frames``: per frame, vmapped, the probe's Rp + 1
                  rows and Eq. 1: the same program as a batched BYOVLA step's probe);
                  a host loop for a policy without a pure sampler

Frames with different instructions share a batch: ``batched.split_params`` passes the sampler's
params leaves that are the same for all frames once (replicated) and stacks the others
(sharded with the frames). ``runner.py`` runs the sweep around it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from byovla_jax import probe
from byovla_jax.batched import probe_deltas_frames, split_params
from byovla_jax.policies.base import Policy, PureSampler
from byovla_jax.sweep.frames import Frame
from byovla_jax.types import Region

AXIS = "items"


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


@dataclasses.dataclass
class Work:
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

    def deltas(self, work: Sequence[Work]) -> list[np.ndarray]:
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
        self, work: Sequence[Work], samplers: Sequence[PureSampler]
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
        treedef, shared, stacked, is_stacked = split_params(
            [samplers[i].params for i in order], self._always_stack
        )
        self._always_stack |= {i for i, st in enumerate(is_stacked) if st}
        put = functools.partial(jax.device_put, device=self.items)
        deltas = probe_deltas_frames(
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
