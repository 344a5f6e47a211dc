"""Several LIBERO episodes at once: a batch of host environments stepped together.

    batch = LiberoBatch(image_size=128)
    batch.reset([Trial("libero_object", 0, init_state=10), Trial("libero_object", 3, 10)])
    while not batch.done.all():
        frames = batch.render()                 # uint8[B, H, W, 3], only at policy calls
        batch.step(actions)                     # float[B, 7]; finished episodes stay frozen

This is the interface the benchmark's closed loop drives (reset a batch of trials, step,
render at policy calls, regions with masks and names, the oracle's re-render without some
regions, success). MuJoCo steps on the host, so the batch is a list: one environment per
slot, each owning its simulation and renderer. Environments are kept by task and reused
by later trials of the same task (making one takes 12-20 s; a reset 0.2-0.3 s).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from byovla_jax.libero.env import SETTLE_STEPS, LiberoEnv
from byovla_jax.libero.scene import SceneRegion
from byovla_jax.libero.suites import task_spec


@dataclasses.dataclass(frozen=True)
class Trial:
    """One episode's scene: a task and a bundled initial state, or a sampled scene.

    Attributes:
      suite: the suite ("libero_object").
      task_id: the task's index in the suite.
      init_state: a bundled initial state (evaluation), or None to sample a scene.
      seed: the placement sampler's seed when ``init_state`` is None.
      floor: the floor's colour, RGBA in [0, 1] (None: its nominal texture).
    """

    suite: str
    task_id: int
    init_state: int | None = None
    seed: int | None = None
    floor: tuple[float, float, float, float] | None = None


class LiberoBatch:
    """B LIBERO episodes stepped together (B is set by each ``reset``).

    Args:
      image_size: side of the square frames in pixels.
      camera: the MuJoCo camera.
      settle_steps: no-op steps after each reset.
    """

    def __init__(
        self, *, image_size: int = 128, camera: str = "agentview", settle_steps: int = SETTLE_STEPS
    ):
        self._options = dict(image_size=image_size, camera=camera, settle_steps=settle_steps)
        self._pool: dict[tuple[str, int], list[LiberoEnv]] = {}
        self.envs: list[LiberoEnv] = []
        self.trials: list[Trial] = []

    def _take(self, trial: Trial, free: dict[tuple[str, int], list[LiberoEnv]]) -> LiberoEnv:
        key = (trial.suite, trial.task_id)
        if free.get(key):
            return free[key].pop()
        env = LiberoEnv(task_spec(*key), **self._options)
        self._pool.setdefault(key, []).append(env)
        return env

    def reset(self, trials: Sequence[Trial]) -> None:
        """Starts one episode per trial (the batch size becomes ``len(trials)``)."""
        free = {k: list(v) for k, v in self._pool.items()}
        self.envs = [self._take(t, free) for t in trials]
        self.trials = list(trials)
        for env, t in zip(self.envs, self.trials, strict=True):
            env.reset(init_state=t.init_state, seed=t.seed, floor=t.floor)

    @property
    def image_size(self) -> int:
        """The side of the frames, pixels."""
        return self._options["image_size"]

    def environment_of(self, scene: Trial) -> LiberoEnv:
        """An environment of ``scene``'s task from the pool (made when there is none), for
        re-rendering saved states between batches: its state is the caller's to set, so a
        running batch's episode may be disturbed if it is one of them."""
        return self._take(scene, {k: list(v) for k, v in self._pool.items()})

    @property
    def size(self) -> int:
        """B, the number of episodes."""
        return len(self.envs)

    @property
    def instructions(self) -> list[str]:
        """The B tasks' language instructions."""
        return [e.task.instruction for e in self.envs]

    @property
    def done(self) -> np.ndarray:
        """bool[B]: the episode succeeded or reached its horizon."""
        return np.array([e.done for e in self.envs], bool)

    @property
    def success(self) -> np.ndarray:
        """bool[B]: LIBERO's goal check."""
        return np.array([e.success for e in self.envs], bool)

    @property
    def steps(self) -> np.ndarray:
        """int[B]: control steps taken since the settle steps."""
        return np.array([e.t for e in self.envs], np.int64)

    def step(self, actions: np.ndarray) -> np.ndarray:
        """Steps every running episode with its row of ``actions`` float[B, 7]; returns ``done``."""
        actions = np.asarray(actions, np.float64)
        if actions.shape != (self.size, 7):
            raise ValueError(f"actions must be [{self.size}, 7], got {actions.shape}")
        for env, a in zip(self.envs, actions, strict=True):
            if not env.done:
                env.step(a)
        return self.done

    def render(self) -> np.ndarray:
        """uint8[B, H, W, 3]: every episode's frame now."""
        return np.stack([e.render() for e in self.envs])

    def proprio(self) -> np.ndarray:
        """float32[B, 8]: every episode's proprioception (``LiberoEnv.proprio``)."""
        return np.stack([e.proprio() for e in self.envs])

    def regions(self) -> list[list[SceneRegion]]:
        """Per episode, its visible regions with their masks on the current frame."""
        return [e.regions() for e in self.envs]

    def render_without(self, keys: Sequence[Sequence[str]]) -> np.ndarray:
        """uint8[B, H, W, 3]: each frame re-rendered without its episode's regions ``keys[b]``."""
        if len(keys) != self.size:
            raise ValueError(f"need {self.size} lists of region keys, got {len(keys)}")
        return np.stack([e.render_without(k) for e, k in zip(self.envs, keys, strict=True)])

    @property
    def pooled(self) -> list[tuple[str, int]]:
        """The (suite, task) of every environment made and not closed, sorted."""
        return sorted(k for k, envs in self._pool.items() for _ in envs)

    def keep_suites(self, suites) -> None:
        """Closes the pooled environments of every suite not in ``suites`` (each one holds
        its own simulation and renderer: about 1 GB), between batches, e.g. when a run moves
        on to the next condition; a batch that used one of them is over (empty)."""
        keep = set(suites)
        closing = [
            e for k in [k for k in self._pool if k[0] not in keep] for e in self._pool.pop(k)
        ]
        if any(e is b for e in closing for b in self.envs):
            self.envs, self.trials = [], []
        for env in closing:
            env.close()

    def close(self) -> None:
        """Closes every environment made so far."""
        for envs in self._pool.values():
            for env in envs:
                env.close()
        self._pool, self.envs, self.trials = {}, [], []
