"""The kitchenette as a robot: observations for a policy server, action chunks executed.

    robot = KitchenetteRobot(seed=0, task=0, condition="objects", max_steps=60)
    obs = robot.observation()        # {"observation/image", "prompt", "regions"} (oracle)
    frame = robot.frame()            # the camera image, carrying the simulator state
    robot.execute(actions)           # f32[T, A] open loop; stops at success or max_steps
                                     # (control_hz > 0: in real time, 1 / control_hz s a step)

Episodes are driven by ``serving.robot.run_episode`` (re-exported here) with one of two
actors, so the only difference between them is where the policy runs:

    remote_actor(client, seed, retry)
                                     every step through an openpi ``WebsocketClientPolicy``
                                     (the oracle's regions travel with the observation);
                                     with ``retry`` the step's observation is resent while
                                     the server says its policy is unavailable
    in_process_actor(spec, policy, seed)
                                     ``Byovla`` + an ``OracleLocalizer`` in this process,
                                     reading the state the frame carries (the kitchenette
                                     evaluation's wiring), step keys
                                     ``session.step_key(seed, t)`` as the server uses them

The scene of (seed, task, condition) is the evaluation's: ``trials.root_state(seed, task,
condition)``, the episode with root key ``key(seed)``; so seed ``protocol.episode_seed(
"evaluation", i)`` with task ``i % 2`` gives evaluation trial i's state
(``trials.trial_state("evaluation", i, 0, condition)``; the policy's keys are the server's
``step_key``, not the evaluation's).
"""

from __future__ import annotations

import jax
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render, trials, truth
from byovla_jax.kitchenette import protocol as kitchen
from byovla_jax.kitchenette.oracle import OracleConfig, OracleLocalizer
from byovla_jax.serving import wire
from byovla_jax.serving.robot import (
    EpisodeResult,
    execute_chunk,
    in_process_actor,
    remote_actor,
    run_episode,
)
from byovla_jax.types import AnnotatedFrame

CONDITIONS = kitchen.CONDITIONS
__all__ = [
    "CONDITIONS",
    "EpisodeResult",
    "KitchenetteRobot",
    "in_process_actor",
    "remote_actor",
    "run_episode",
]


@jax.jit
def _step(state: env.State, action) -> tuple[env.State, jax.Array]:
    """One control step and whether the episode succeeded at it."""
    nxt = env.step(state, action)
    return nxt, env.success(nxt)


class KitchenetteRobot:
    """One kitchenette episode seen as a robot (unbatched)."""

    def __init__(
        self,
        seed: int = 0,
        task: int = 0,
        condition: str = "nominal",
        *,
        max_steps: int = 60,
        size: int = render.DEFAULT_SIZE,
        oracle: OracleConfig | None = None,
        send_regions: bool = True,
        control_hz: float = 0.0,
    ):
        if condition not in CONDITIONS:
            raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
        if not 0 <= task < len(cat.TASKS):
            raise ValueError(f"task must be in [0, {len(cat.TASKS)}), got {task}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if not control_hz >= 0:
            raise ValueError(f"control_hz must be >= 0, got {control_hz}")
        self.state = trials.root_state(seed, task, condition)
        self.task, self.condition, self.size, self.max_steps = task, condition, size, max_steps
        self.instruction = cat.INSTRUCTIONS[task]
        self.oracle = OracleLocalizer(oracle or OracleConfig())  # the robot's own perception
        self.send_regions = send_regions
        self.period_s = 1.0 / control_hz if control_hz else 0.0  # 0: as fast as it computes
        self.steps, self.success = 0, False

    @property
    def done(self) -> bool:
        """Whether the episode is over: the task succeeded or ``max_steps`` were executed."""
        return self.success or self.steps >= self.max_steps

    def frame(self) -> AnnotatedFrame:
        """The uint8[H, W, 3] camera image of the current state, carrying that state and its
        int[H, W] labels (``render.frame``: what the oracle reads)."""
        return truth.frame(self.state, self.size)

    def observation(self) -> dict:
        """What the robot sends a policy server: image, prompt and (``send_regions``) the
        regions its oracle finds on the frame."""
        frame = self.frame()
        obs = {wire.OBS_IMAGE: np.asarray(frame), wire.PROMPT: self.instruction}
        if self.send_regions:
            obs[wire.REGIONS] = wire.regions_to_wire(self.oracle.localize(frame, self.instruction))
        return obs

    def execute(self, actions) -> None:
        """Runs a chunk f32[T, A] open loop, each step taking at least ``1 / control_hz`` s
        (a real robot's pace); stops at success or ``max_steps``."""
        execute_chunk(self, actions, self._step, self.period_s)

    def _step(self, action) -> None:
        self.state, ok = _step(self.state, action)
        self.steps += 1
        self.success = bool(ok)

    def object_goal_cm(self) -> float:
        """Horizontal distance of the task object from its goal, in cm."""
        return float(trials.object_goal_distance(self.state) * 100)

    def measures(self) -> dict[str, float]:
        """What an episode's outcome line reports: ``object_goal_cm``."""
        return {"object_goal_cm": self.object_goal_cm()}

    def localizer(self) -> OracleLocalizer:
        """A fresh oracle localizer with this robot's settings (the in-process episode's)."""
        return OracleLocalizer(self.oracle.config)
