"""LIBERO behind the benchmark's environment interface (``benchmark/environment.py``).

    env = LiberoEnvironment([Trial("libero_object", 0, init_state=10), ...], [10, ...],
                            root_keys, size=128)
    images = env.render()            # uint8[B, H, W, 3], B MuJoCo renders
    frames = env.frames(images)      # each carrying its env, state, regions and ORACLE
    env.step(chunks)                 # f32[B, T, 7] open loop; finished trials frozen
    env.done                         # bool[B]: LIBERO's success so far

A batch is a ``LiberoBatch`` (one host MuJoCo environment per trial). A trial's root key is
the protocol's (``protocol.trial_root_key(split, seed, trial)``), from which the closed loop
derives its policy and edit streams (``benchmark.environment.trial_key``); the scene itself
is the trial's bundled initial state (or its sampler seed), so it does not depend on the
key. ``simulator.LIBERO`` builds these batches from the protocol.

``ORACLE`` (a ``benchmark.oracle.FrameOracle``) builds LIBERO's oracle parts from a frame's
truth: the localizer lists the task-irrelevant regions with their true masks (every
object and fixture but the goal's, and the floor, table and walls); the object editor
re-renders the frame's state with the objects under a mask hidden; the background editor
re-renders it with the nominal floor where the ``floor`` condition recoloured it (every
other surface is nominal in every condition: "unchanged").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import numpy as np

from byovla_jax.libero.env import LiberoEnv
from byovla_jax.libero.vector import LiberoBatch, Trial
from byovla_jax.types import Region, annotate, frame_info


class LiberoState(NamedTuple):
    """A trial's state on the host: its scene (the task's environment) and its flattened
    MuJoCo state, float64[D] (``LiberoEnv.sim``'s)."""

    scene: Trial
    state: np.ndarray


class LiberoEnvironment:
    """B LIBERO trials stepped together; an ``Environment`` (``benchmark.environment``).

    Args:
      scenes: the B trials' scenes (suite, task, bundled initial state or sampler seed).
      trials: the B trial indices, in row order.
      root_keys: the B trials' root keys [B] (or a sequence of B keys).
      size: frame side in pixels.
      batch: a ``LiberoBatch`` to reuse (its environments are kept by task), or None.
      instructions: the B instructions the policy gets (None: each task's own).
      tasks: the B trials' task ids as the records name them (None: each suite's own; the
        protocol names a distractor suite's task by its nominal task).
    """

    def __init__(
        self,
        scenes: Sequence[Trial],
        trials: Sequence[int],
        root_keys,
        size: int,
        batch: LiberoBatch | None = None,
        instructions: Sequence[str] | None = None,
        tasks: Sequence[int] | None = None,
    ):
        if len(scenes) != len(trials):
            raise ValueError(f"{len(scenes)} scenes for {len(trials)} trials")
        self.batch = batch or LiberoBatch(image_size=size)
        self.batch.reset(scenes)
        self.trials = [int(i) for i in trials]
        self.scenes = list(scenes)
        self.tasks = [int(t) for t in (tasks or [s.task_id for s in scenes])]
        self.instructions = list(instructions or self.batch.instructions)
        if len(self.instructions) != len(self.trials):
            raise ValueError(f"{len(self.instructions)} instructions for {len(self.trials)} trials")
        self.root_keys = jax.numpy.stack(list(root_keys))
        if len(self.root_keys) != len(self.trials):
            raise ValueError(f"{len(self.root_keys)} root keys for {len(self.trials)} trials")

    @property
    def done(self) -> np.ndarray:
        """bool[B]: the trials that succeeded so far (by LIBERO's own check)."""
        return self.batch.success

    def render(self) -> np.ndarray:
        """uint8[B, H, W, 3]: the B agentview frames now (upright)."""
        return self.batch.render()

    def frames(self, images: np.ndarray) -> list[np.ndarray]:
        """The images of the last render, each carrying its env, MuJoCo state, regions and
        ``ORACLE`` (``types.frame_info``)."""
        return [
            annotate(np.asarray(img), env=e, state=_state(e), regions=e.regions(), oracle=ORACLE)
            for img, e in zip(images, self.batch.envs, strict=True)
        ]

    def step(self, chunks: np.ndarray) -> None:
        """Executes chunks f32[B, T, 7] open loop; a trial stops at its success or horizon."""
        chunks = np.asarray(chunks)
        if chunks.ndim != 3 or chunks.shape[0] != self.batch.size:
            raise ValueError(f"chunks must be [{self.batch.size}, T, 7], got {chunks.shape}")
        for t in range(chunks.shape[1]):
            if self.batch.done.all():
                return
            self.batch.step(chunks[:, t])

    def records(self) -> list[dict]:
        """Per trial: trial, task (``tasks``'), suite, the suite's task id, init_state, seed,
        success, control steps taken."""
        rows = zip(
            self.trials, self.tasks, self.scenes, self.batch.success, self.batch.steps, strict=True
        )
        return [
            dict(
                trial=i,
                task=task,
                suite=s.suite,
                suite_task=s.task_id,
                init_state=s.init_state,
                seed=s.seed,
                success=bool(ok),
                steps=int(t),
            )
            for i, task, s, ok, t in rows
        ]

    def states(self) -> list[LiberoState]:
        """Per trial: its scene and flattened MuJoCo state (``LiberoState``)."""
        return [
            LiberoState(s, _state(e)) for s, e in zip(self.scenes, self.batch.envs, strict=True)
        ]


def _state(env: LiberoEnv) -> np.ndarray:
    return np.asarray(env.sim.get_state().flatten(), np.float64)


def _truth(image) -> tuple[LiberoEnv, np.ndarray, list]:
    info = frame_info(image)
    if "env" not in info:
        raise ValueError("a LIBERO oracle part needs a frame from LiberoEnvironment.frames")
    return info["env"], info["state"], info["regions"]


class OracleLocalizer:
    """The true task-irrelevant regions of a LIBERO frame (names, kinds, visible masks).

    Args:
      include_backgrounds: list the floor, table and walls as well as the objects.
    """

    needs_frame_info = True

    def __init__(self, include_backgrounds: bool = True):
        self.include_backgrounds = include_backgrounds

    def localize(self, image, instruction: str) -> list[Region]:
        """The frame's visible regions that are not the goal's, as ``types.Region``."""
        del instruction  # relevance comes from the task's BDDL goal
        _, _, regions = _truth(image)
        keep = [r for r in regions if not r.info.relevant]
        if not self.include_backgrounds:
            keep = [r for r in keep if r.info.kind == "object"]
        return [r.region for r in keep]

    def reset(self) -> None:
        """Starts an episode (nothing to draw: this oracle never misses)."""


def _render_at(env: LiberoEnv, state: np.ndarray, render) -> np.ndarray:
    """``render()`` of the frame's state (``state``), not the env's latest; the env's state
    is put back after."""
    now = _state(env)
    if np.array_equal(now, state):
        return render()
    env.sim.set_state_from_flattened(state)
    env.sim.forward()
    try:
        return render()
    finally:
        env.sim.set_state_from_flattened(now)
        env.sim.forward()


def _hidden(image) -> list[str]:
    """The region keys an earlier oracle edit of this frame hid (none on a rendered frame)."""
    return list(frame_info(image).get("hidden", ()))


def _carrying(out: np.ndarray, image, **more) -> np.ndarray:
    """``out`` carrying ``image``'s truth (and ``more``), so a later oracle part reads it."""
    return annotate(out, **{**frame_info(image), **more})


class OracleObjectEditor:
    """The frame's state re-rendered without the objects a mask covers (half their pixels),
    and without those an earlier oracle edit hid; the result carries the frame's truth and
    the hidden keys, so the background editor after it renders the same scene."""

    needs_frame_info = True

    def __call__(self, image, mask: np.ndarray) -> np.ndarray:
        """uint8[H, W, 3]: ``image`` without the objects under ``mask`` (bool[H, W])."""
        env, state, regions = _truth(image)
        mask = np.asarray(mask, bool)
        hidden = _hidden(image)
        keys = [
            r.info.key
            for r in regions
            if r.info.kind == "object"
            and r.info.key not in hidden
            and (r.mask & mask).sum() * 2 >= r.mask.sum()
        ]
        if not keys:
            return _carrying(np.array(image, copy=True), image)
        hidden += keys
        out = _render_at(env, state, lambda: env.render_without(hidden))
        return _carrying(out, image, hidden=tuple(hidden))


class OracleBackgroundEditor:
    """The masked surface re-rendered in its nominal look: the floor of the ``floor``
    condition; every other surface is nominal in every condition and comes back unchanged.
    Objects an earlier oracle edit hid stay hidden in the re-render."""

    needs_frame_info = True

    def __call__(self, key, policy, image, mask, instruction: str, *, tau: float, probe=None):
        """(the frame with the floor nominal under ``mask``, info: outcome "oracle" when the
        floor was restored, else "unchanged")."""
        del key, policy, instruction, tau, probe
        edited = self.fill(image, mask)
        changed = bool((edited != np.asarray(image)).any())
        info: dict[str, Any] = dict(
            outcome="oracle" if changed else "unchanged", edited=changed, colour=None, surface=None
        )
        why = "the floor re-rendered nominal" if changed else "the surface is nominal"
        return edited, info | {"why": why}

    def fill(self, image, mask: np.ndarray, colour=None) -> np.ndarray:
        """uint8[H, W, 3]: ``image`` with the nominal floor's render under ``mask``, carrying
        the frame's truth."""
        del colour
        env, state, _ = _truth(image)
        out = np.array(image, copy=True)
        if not env.floor_changed:
            return _carrying(out, image)
        hidden = _hidden(image)

        def nominal_floor() -> np.ndarray:
            with env.floor_look.nominal():
                return env.render_without(hidden) if hidden else env.render()

        nominal = _render_at(env, state, nominal_floor)
        mask = np.asarray(mask, bool)
        out[mask] = nominal[mask]
        return _carrying(out, image)


class LiberoOracle:
    """LIBERO's oracle parts by kind, from keyword options (a ``FrameOracle``)."""

    def localizer(self, **options) -> OracleLocalizer:
        """The oracle localizer (option: ``include_backgrounds``)."""
        return OracleLocalizer(**options)

    def object_editor(self, **options) -> OracleObjectEditor:
        """The oracle object editor (no options)."""
        if options:
            raise ValueError(f"LIBERO's oracle object editor takes no options, got {options}")
        return OracleObjectEditor()

    def background_editor(self, **options) -> OracleBackgroundEditor:
        """The oracle background editor (no options)."""
        if options:
            raise ValueError(f"LIBERO's oracle background editor takes no options, got {options}")
        return OracleBackgroundEditor()


ORACLE = LiberoOracle()
