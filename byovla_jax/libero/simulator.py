"""LIBERO as the benchmark's ``Simulator`` (``benchmark/environment.py``): the protocol's
names, its batches of trials, and its side of the removal analysis.

    env = LIBERO.environment("screening", 0, "with_mug", [0, 1, 2], 128)   # at reset

A batch is one bundled initial-state index: its trials are the 10 tasks of that state
(``batch_of``), so a run of N states per task makes one environment per task and condition
and reuses it for every later batch and cell (``LiberoBatch`` keeps them by task; making
one takes 5-20 s). A batch of another suite (the next condition) closes the previous
suite's environments, so at most one suite's 10 are held (each holds its simulation and
renderer); ``close`` closes the rest.

Removal analysis: a region's counterfactual is the same MuJoCo state re-rendered with the
region's geoms hidden (``LiberoEnv.render_without``) for an object, with its nominal look
for the floor of the ``floor`` condition (every other surface is nominal), then all the
frame's object regions together.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from byovla_jax.benchmark.environment import SET_NAME, RemovalFrame
from byovla_jax.libero import protocol
from byovla_jax.libero.environment import ORACLE, LiberoEnvironment, LiberoOracle, LiberoState
from byovla_jax.libero.scene import SceneRegion
from byovla_jax.libero.vector import LiberoBatch
from byovla_jax.types import Region

DISTRACTION_CONDITIONS = tuple(c for c in protocol.CONDITIONS if c != "nominal")


@functools.cache
def _matching_task(suite: str, task: int) -> int:
    from byovla_jax.libero.suites import matching_task

    return matching_task(protocol.SUITE, task, suite)


@functools.cache
def _instruction(task: int) -> str:
    """The nominal task's instruction, the policy's in every condition (``protocol``)."""
    from byovla_jax.libero.suites import task_spec

    return task_spec(protocol.SUITE, task).instruction


class Libero:
    """LIBERO's ``Simulator``: ``libero_object`` and its distractor suites (``protocol``).

    Args:
      batch: the ``LiberoBatch`` whose environments the trials run in (None: one is made
        on first use, at the protocol's frame size).
    """

    name = "libero"
    conditions = protocol.CONDITIONS
    splits = tuple(protocol.SPLIT_STATES)
    methods = (*protocol.METHODS, *protocol.VARIANTS)
    calibrated_tau = protocol.TAU
    protocol_file = "byovla_jax/libero/protocol.py"
    distraction_conditions = DISTRACTION_CONDITIONS
    oracle: LiberoOracle = ORACLE
    frame_size = protocol.FRAME_SIZE  # the policy resizes to its own input

    def __init__(self, batch: LiberoBatch | None = None):
        self._batch = batch

    def _pool(self, size: int) -> LiberoBatch:
        if self._batch is None:
            self._batch = LiberoBatch(image_size=size)
        made = self._batch.image_size
        if made != size:
            raise ValueError(f"this simulator renders {made} px frames, asked for {size}")
        return self._batch

    def batch_of(self, trial: int) -> int:
        """The initial-state index of trial ``trial``: a batch holds one state's 10 tasks."""
        return int(trial) // protocol.NUM_TASKS

    def task_of(self, trial: int) -> int:
        """The ``libero_object`` task of trial ``trial`` (``protocol.trial_task``)."""
        return protocol.trial_task(trial)

    def instruction_of(self, trial: int) -> str:
        """The instruction the policy gets in trial ``trial``: its nominal task's, in every
        condition (``protocol``)."""
        return _instruction(protocol.trial_task(trial))

    def scene(self, split: str, condition: str, trial: int):
        """The trial's scene (``protocol.trial_scene``, tasks matched across suites)."""
        return protocol.trial_scene(split, condition, trial, task_of=_matching_task)

    def environment(
        self, split: str, seed: int, condition: str, trials: Sequence[int], size: int
    ) -> LiberoEnvironment:
        """Trials ``trials`` of run ``seed`` in ``split`` and ``condition`` at reset, rendering
        ``size`` x ``size`` frames."""
        scenes = [self.scene(split, condition, i) for i in trials]
        pool = self._pool(size)
        pool.keep_suites({s.suite for s in scenes})  # at most one condition's suite in memory
        keys = [protocol.trial_root_key(split, seed, i) for i in trials]
        texts = [self.instruction_of(i) for i in trials]
        tasks = [protocol.trial_task(i) for i in trials]
        return LiberoEnvironment(scenes, trials, keys, size, pool, texts, tasks)

    def _env_of(self, state: LiberoState, size: int):
        """An environment of the state's task, set to the state (nothing else moves)."""
        env = self._pool(size).environment_of(state.scene)
        if env.floor_look is not None:
            env.floor_look.set(state.scene.floor)
        env.sim.set_state_from_flattened(np.asarray(state.state, np.float64))
        env.sim.forward()
        return env

    def removal_frames(self, keys, states, size: int, instructions) -> list[RemovalFrame]:
        """The removal analysis' frame of each ``LiberoState``: rendered, its task-irrelevant
        regions (true masks) and a case per object region, then all of them together."""
        frames = []
        for key, state, text in zip(keys, states, instructions, strict=True):
            env = self._env_of(state, size)
            image = env.render()
            irrelevant = [r for r in env.regions() if not r.info.relevant]
            frames.append(
                RemovalFrame(
                    key, image, text, [r.region for r in irrelevant], _cases(state, irrelevant)
                )
            )
        return frames

    def counterfactual_images(self, frames: Sequence[RemovalFrame], rows: int) -> np.ndarray:
        """uint8[F, rows, H, W, 3]: each frame, then its cases re-rendered without their
        regions, padded with the frame."""
        size = frames[0].image.shape[0]
        out = np.empty((len(frames), rows, *frames[0].image.shape), np.uint8)
        for j, f in enumerate(frames):
            renders = []
            for _, (state, keys), _ in f.cases:
                env = self._env_of(state, size)
                renders.append(
                    env.render_nominal_floor() if keys == FLOOR else env.render_without(keys)
                )
            out[j] = [f.image, *renders, *[f.image] * (rows - 1 - len(renders))]
        return out

    def close(self) -> None:
        """Closes every environment made so far."""
        if self._batch is not None:
            self._batch.close()


FLOOR = "nominal floor"  # a case's counterfactual: the floor re-rendered nominal


def _cases(state: LiberoState, regions: list[SceneRegion]) -> list[tuple]:
    """(region, (state, keys to hide or ``FLOOR``), members) per object region and, where
    the floor is recoloured, the floor; then the set of all the object regions."""
    objects = [r for r in regions if r.info.kind == "object"]
    cases = [(r.region, (state, [r.info.key]), [r.info.name]) for r in objects]
    if state.scene.floor is not None:
        cases += [
            (r.region, (state, FLOOR), [r.info.name]) for r in regions if r.info.key == "floor"
        ]
    if len(objects) >= 2:
        union = Region(SET_NAME, "object", np.logical_or.reduce([r.mask for r in objects]))
        cases.append(
            (union, (state, [r.info.key for r in objects]), [r.info.name for r in objects])
        )
    return cases


LIBERO = Libero()
