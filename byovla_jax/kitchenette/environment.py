"""The kitchenette behind the benchmark's environment interface (``benchmark/environment.py``).

    env = KITCHENETTE.environment("evaluation", 0, "objects", [1, 3, 5], 64)
    images = env.render()            # uint8[3, 64, 64, 3]: one vmapped render program
    env.step(chunks)                 # f32[3, T, 7]: one jitted scan of vmapped env.step

A batch is a State of [B] arrays (``trials.trial_states``), stepped in JAX. Trial i's root
key is ``trials.trial_keys``'s (``protocol.episode_seed``), from which its scene, its reset
and (through ``benchmark.environment.trial_key``) its policy and edit noise all come.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render, trials, truth
from byovla_jax.kitchenette import removal as kitchenette_removal


def _frozen_where_done(done, new, old):
    """``old`` for the finished episodes of ``done`` [B], ``new`` for the others."""
    return jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), old, new)


@jax.jit
def _execute(states, chunks, done):
    """Executes chunks f32[B, T, 7] open loop; finished episodes stay frozen."""

    def body(carry, a):
        s, d = carry
        nxt = jax.vmap(env.step)(s, a)
        nxt = jax.tree.map(functools.partial(_frozen_where_done, d), nxt, s)
        d = d | jax.vmap(env.success)(nxt)
        return (nxt, d), None

    (states, done), _ = jax.lax.scan(body, (states, done), jnp.moveaxis(chunks, 1, 0))
    return states, done


class KitchenetteEnvironment:
    """Trials ``trials`` (all of one task) of run ``seed`` in ``split`` and ``condition``,
    simulated together; an ``Environment`` (``benchmark.environment``)."""

    def __init__(self, split: str, seed: int, condition: str, idx: Sequence[int], size: int):
        tasks = {trials.trial_task(i) for i in idx}
        if len(tasks) != 1:
            raise ValueError(f"an episode batch holds the trials of one task, got tasks {tasks}")
        self.trials, self.size = [int(i) for i in idx], int(size)
        self.instructions = [cat.INSTRUCTIONS[trials.trial_task(i)] for i in self.trials]
        self.root_keys = trials.trial_keys(split, self.trials, seed)
        self.batch = trials.trial_states(split, self.trials, seed, condition)
        self.done = jnp.zeros(len(self.trials), bool)
        self._labels = None

    def render(self) -> np.ndarray:
        """uint8[B, H, W, 3]: the B camera images (their label maps kept for ``frames``)."""
        images, self._labels = map(np.asarray, render.render_batch(self.batch, self.size))
        return images

    def frames(self, images: np.ndarray) -> list[np.ndarray]:
        """The images of the last render, each carrying its state and label map."""
        return truth.frames(self.batch, images, self._labels)

    def step(self, chunks: np.ndarray) -> None:
        """Executes chunks f32[B, T, 7] open loop (finished trials frozen)."""
        self.batch, self.done = _execute(self.batch, jnp.asarray(chunks), self.done)

    def records(self) -> list[dict]:
        """Per trial: trial, task, success, the task object's distance from its goal (cm)."""
        dist = trials.object_goal_distance(jax.device_get(self.batch))
        return [
            {
                "trial": i,
                "task": trials.trial_task(i),
                "success": bool(d),
                "object_goal_cm": round(float(x) * 100, 3),
            }
            for i, d, x in zip(self.trials, np.asarray(self.done), dist, strict=True)
        ]

    def states(self) -> list[env.State]:
        """Per trial: its current state, unbatched host arrays."""
        host = jax.device_get(self.batch)
        return [render.unbatch(host, b) for b in range(len(self.trials))]


@dataclasses.dataclass(frozen=True)
class Kitchenette:
    """The kitchenette as the benchmark's ``Simulator``: its protocol's names, its batches."""

    name: str = "kitchenette"
    conditions: tuple[str, ...] = protocol.CONDITIONS
    splits: tuple[str, ...] = ("evaluation", "screening")
    methods: tuple[str, ...] = (*protocol.METHODS, *protocol.VARIANTS)
    calibrated_tau: dict[str, float] | None = dataclasses.field(
        default_factory=lambda: protocol.TAU_CAL
    )
    protocol_file: str = "byovla_jax/kitchenette/protocol.py"
    distraction_conditions: tuple[str, ...] = kitchenette_removal.DISTRACTION_CONDITIONS
    oracle: truth.KitchenetteOracle = truth.ORACLE
    frame_size: int | None = None  # the policy's input size

    def batch_of(self, trial: int) -> int:
        """The task of trial ``trial``: a batch holds the trials of one task."""
        return trials.trial_task(trial)

    def task_of(self, trial: int) -> int:
        """The task of trial ``trial`` (``trials.trial_task``)."""
        return trials.trial_task(trial)

    def environment(
        self, split: str, seed: int, condition: str, trials: Sequence[int], size: int
    ) -> KitchenetteEnvironment:
        """The trials at reset (``trials.trial_states``), rendering ``size`` pixels."""
        return KitchenetteEnvironment(split, seed, condition, trials, size)

    def removal_frames(self, keys, states, size: int, instructions) -> list:
        """The removal analysis' frames of kitchenette states (``removal.removal_frame``)."""
        return [
            kitchenette_removal.removal_frame(k, s, size, t)
            for k, s, t in zip(keys, states, instructions, strict=True)
        ]

    def counterfactual_images(self, frames, rows: int) -> np.ndarray:
        """uint8[F, rows, H, W, 3] (``removal.counterfactual_images``)."""
        return kitchenette_removal.counterfactual_images(frames, rows)


KITCHENETTE = Kitchenette()
