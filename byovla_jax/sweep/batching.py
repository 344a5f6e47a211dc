"""The sweep's batched probe: Deltas for a batch of frames in one jitted step, sharded.

    frame_key     the probe key of a frame (episode e, step s): ``fold_in(fold_in(key(seed),
                  e), s)``, so a frame's Deltas do not depend on its batch or the devices
    local_mesh    a 1-D named mesh ("items") over this process's devices
    BatchProber   Deltas for batches of ``Work`` (a frame and its regions): frames sharded over
                  the mesh, regions padded to a common bucket, ONE jitted step per batch
                  (``batched.probe_frames``: per frame, vmapped, the probe's Rp + 1 rows and
                  Eq. 1: the same program as a batched BYOVLA step's probe); a host loop for
                  a policy without a pure sampler

Frames with different instructions share a batch: ``batched.split_params`` passes the sampler's
params leaves that are the same for all frames once (replicated) and stacks the others
(sharded with the frames). ``runner.py`` runs the sweep around it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from byovla_jax import batched, padding, probe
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
    """Computes Deltas for batches of frames, sharded over a mesh (host loop for non-JAX).

    The batch runs through the probe driver's pieces (``batched``: the one-call decision,
    the mask stacking, the frames' params and keys in row order, the vmapped probe), its
    frames padded to a multiple of the devices (``padding.device_multiple``, at least
    ``batch_size``) and its inputs placed on the mesh; frame f's key is ``frame_key``.
    """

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
            (s,) = batched.pure_samplers(self.policy, [instruction], self.config.samples_per_row)
            self._samplers[instruction] = s
        return self._samplers[instruction]

    def _keys(self, work: Sequence[Work]) -> jax.Array:
        """key[F]: ``frame_key`` of every frame."""
        return jax.vmap(lambda e, s: frame_key(self.seed, e, s))(
            jnp.asarray([w.frame.episode for w in work]),
            jnp.asarray([w.frame.step for w in work]),
        )

    def deltas(self, work: Sequence[Work]) -> list[np.ndarray]:
        """f32[R_f] per frame, in order: one sharded call when the frames' rows can share
        one (``batched.one_call``), else frame by frame (``probe.sensitivity``)."""
        samplers = [self._sampler(w.frame.instruction) for w in work]
        if batched.one_call(samplers):
            return self._jax_deltas(work, samplers)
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

    def _jax_deltas(
        self, work: Sequence[Work], samplers: Sequence[PureSampler]
    ) -> list[np.ndarray]:
        shapes = {w.frame.image.shape for w in work}
        if len(shapes) > 1:
            raise ValueError(f"frames of one batch differ in shape: {sorted(shapes)}")
        n = len(work)
        # Always the full batch: one compilation for the whole sweep.
        order = padding.pad_order(
            n, padding.device_multiple(n, self.mesh.devices.size, self.batch_size)
        )
        prepared = [probe.prepare_masks(w.frame.image, w.regions, self.config) for w in work]
        batch = batched.stack_params(samplers, self._keys(work), order, self._always_stack)
        self._always_stack |= {i for i, st in enumerate(batch.is_stacked) if st}
        frames = batched.stack_frames(prepared, order)
        deltas = batched.probe_frames(
            batch, frames, self.config, (self.replicated, self.items)
        )  # [padded_n, Rp]
        return [deltas[i, : len(w.regions)] for i, w in enumerate(work)]
