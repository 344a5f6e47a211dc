"""The benchmark's environment interface: what a simulator gives the closed loop.

    env = simulator.environment(split, seed, condition, trials, size)   # B trials at reset
    images = env.render()         # uint8[B, H, W, 3] at a policy call (only there)
    frames = env.frames(images)   # the same B images, each carrying what the oracle reads
    env.step(chunks)              # f32[B, T, A] executed open loop; finished trials frozen
    env.done                      # bool[B]: the trials that succeeded so far
    env.records()                 # per trial: its record's simulator fields

One ``Environment`` is a batch of B trials stepped together: the kitchenette's is one
JAX-vmapped batch of states (``kitchenette/environment.py``); a host simulator's (LIBERO,
MuJoCo) is a vector of host environments behind the same methods. The loop
(``benchmark/episodes.py``) renders only at policy calls, edits the frames of the running
trials, samples one chunk per trial in one policy call and steps the batch.

A frame handed to BYOVLA carries its simulator's truth (``types.frame_info(frame)``): the
kitchenette's frames carry their state and label map, which its oracle parts read
(``kitchenette/oracle.py``): the regions with masks and names, their task relevance, and a
re-render without some regions.

Keys: every trial has one root key (``Environment.root_keys``, the simulator's seeding of
trial i of a split and run), and every random stream of its episode is derived from it by
one function, :func:`trial_key`: stream ``name`` of the root, folded with the policy call.
The closed loop draws policy call q's action noise from ``trial_key(root, POLICY, q)`` and
its BYOVLA step (probe, edits) from ``trial_key(root, EDIT, q)``; the removal analysis
derives the probe's key of call q from the same edit key. So a trial's outcome depends on
its own keys only, never on the trials beside it, and every method sees the same noise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import jax
import numpy as np

from byovla_jax.rng import named_key
from byovla_jax.types import Region

POLICY = "policy"  # the stream of the policy's action noise
EDIT = "edit"  # the stream of the BYOVLA step's keys (probe, colour search)


def trial_key(root: jax.Array, stream: str, call: int | None = None) -> jax.Array:
    """The key of stream ``stream`` of a trial with root key ``root``, at policy call ``call``.

    ``fold_in(named_key(root, stream), call)`` (``named_key(root, stream)`` when ``call`` is
    None); traceable and vmappable over ``root``. The one derivation of a trial's keys.
    """
    key = named_key(root, stream)
    return key if call is None else jax.random.fold_in(key, call)


_trial_keys = jax.jit(jax.vmap(trial_key, in_axes=(0, None, None)), static_argnums=(1,))


def trial_keys(roots: jax.Array, stream: str, call: int) -> jax.Array:
    """``trial_key`` of every root key of ``roots`` [B] at policy call ``call``: keys [B]."""
    return _trial_keys(roots, stream, call)


@runtime_checkable
class Environment(Protocol):
    """A batch of B trials of one simulator, stepped together (see the module docstring).

    Attributes:
      trials: the B trial indices, in row order.
      instructions: the B task instructions (str), in row order.
      root_keys: the B trials' root keys [B] (``trial_key`` derives their streams).
      done: bool[B], host or device: the trials that succeeded (they stay frozen).
    """

    trials: Sequence[int]
    instructions: Sequence[str]
    root_keys: jax.Array
    done: Any

    def render(self) -> np.ndarray:
        """uint8[B, H, W, 3]: the camera images of the B trials now (at a policy call)."""
        ...

    def frames(self, images: np.ndarray) -> list[np.ndarray]:
        """The B images of the last ``render`` as frames carrying the simulator's truth
        (``types.frame_info``), what the oracle parts read; each uint8[H, W, 3]."""
        ...

    def step(self, chunks: np.ndarray) -> None:
        """Executes action chunks f32[B, T, A] open loop; a finished trial stays frozen and
        a trial is done at its first success."""
        ...

    def records(self) -> list[dict]:
        """Per trial, in row order: ``trial``, ``success`` and the simulator's own fields."""
        ...

    def states(self) -> list[Any]:
        """Per trial, in row order: its current state on the host (the simulator's type),
        what the simulator's removal analysis re-renders."""
        ...


@runtime_checkable
class Simulator(Protocol):
    """A benchmark's simulator: its protocol's names and its batches of trials.

    Attributes:
      name: the benchmark's name ("kitchenette").
      conditions: the evaluation conditions, "nominal" first.
      splits: the splits a run may use (disjoint seed ranges).
      methods: the methods and variants its protocol declares.
      calibrated_tau: {"object", "background"}: thresholds calibrated on the simulator's
        calibration split, or None before the calibration.
      protocol_file: the repository path of the frozen protocol (provenance).
      distraction_conditions: the conditions the removal analysis covers.
      oracle: the simulator's ``benchmark.oracle.FrameOracle`` (what its frames carry).
      frame_size: the side of the frames it renders for a policy, pixels, or None for the
        policy's own input size (``frame_size(simulator, policy)``).
    """

    name: str
    conditions: tuple[str, ...]
    splits: tuple[str, ...]
    methods: tuple[str, ...]
    calibrated_tau: dict[str, float] | None
    protocol_file: str
    distraction_conditions: tuple[str, ...]
    oracle: Any
    frame_size: int | None

    def batch_of(self, trial: int) -> int:
        """The batch a trial runs in (the kitchenette's: its task)."""
        ...

    def task_of(self, trial: int) -> int:
        """The task of trial ``trial`` (what the removal analysis' rows name)."""
        ...

    def environment(
        self, split: str, seed: int, condition: str, trials: Sequence[int], size: int
    ) -> Environment:
        """Trials ``trials`` (all of one batch) of run ``seed`` in ``split`` and
        ``condition``, at reset, rendering ``size`` x ``size`` frames."""
        ...

    def removal_frames(self, keys, states, size: int, instructions) -> list[RemovalFrame]:
        """The removal analysis' frame of each state (``Environment.states``' type) with its
        probe key and instruction: rendered, its regions and its counterfactual cases."""
        ...

    def counterfactual_images(self, frames: Sequence[RemovalFrame], rows: int) -> np.ndarray:
        """uint8[F, rows, H, W, 3]: frame f's image, then each of its cases' counterfactual
        rendered, padded to ``rows`` with the image."""
        ...


def frame_size(simulator: Simulator, policy) -> int:
    """The side of the frames ``simulator`` renders for ``policy``, pixels: its own
    ``frame_size``, else the policy's input size (``policy.image_size[0]``)."""
    return int(simulator.frame_size or policy.image_size[0])


@dataclasses.dataclass
class RemovalFrame:
    """One frame of the removal analysis (``benchmark.removal``), as a simulator builds it.

    Attributes:
      key: the probe's key of this frame (``removal.probe_key``).
      image: uint8[H, W, 3], the frame.
      instruction: the task instruction.
      regions: the frame's task-irrelevant regions (true masks), as BYOVLA's probe sees them.
      cases: (region, counterfactual, members) of every region the simulator can remove,
        then the set of all object regions (``removal.SET_NAME``) when at least two; the
        counterfactual is the simulator's (the kitchenette: the state without the region),
        rendered by ``Simulator.counterfactual_images``.
    """

    key: jax.Array
    image: np.ndarray
    instruction: str
    regions: list[Region]
    cases: list[tuple[Region, Any, list[str]]]

    @property
    def sets(self) -> list[Region]:
        """The set regions among the cases (all object regions removed together)."""
        return [c[0] for c in self.cases if c[0].name == SET_NAME]


SET_NAME = "all objects"  # the case of every object region of a frame removed together
