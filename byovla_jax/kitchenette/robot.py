"""The kitchenette as a robot: observations for a policy server, action chunks executed.

    robot = KitchenetteRobot(seed=0, task=0, condition="objects", max_steps=60)
    obs = robot.observation()        # {"observation/image", "prompt", "regions"} (oracle)
    frame = robot.frame()            # the camera image, carrying the simulator state
    robot.execute(actions)           # f32[T, A] open loop; stops at success or max_steps
                                     # (control_hz > 0: in real time, 1 / control_hz s a step)

Episodes are driven by :func:`run_episode` with one of two actors, so the only difference
between them is where the policy runs:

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

import dataclasses
import time

import jax
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render, trials, truth
from byovla_jax.kitchenette import protocol as kitchen
from byovla_jax.kitchenette.oracle import OracleConfig, OracleLocalizer
from byovla_jax.serving import retry as retrying
from byovla_jax.serving import wire
from byovla_jax.serving.session import ByovlaSpec, step_key
from byovla_jax.types import AnnotatedFrame

CONDITIONS = kitchen.CONDITIONS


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
        actions = np.asarray(actions, np.float32)
        if actions.ndim != 2 or actions.shape[1] != 7:
            raise ValueError(f"expected an action chunk [T, 7], got shape {actions.shape}")
        for a in actions:
            if self.done:
                return
            t0 = time.monotonic()
            self.state, ok = _step(self.state, a)
            self.steps += 1
            self.success = bool(ok)
            if self.period_s:
                time.sleep(max(0.0, self.period_s - (time.monotonic() - t0)))

    def object_goal_cm(self) -> float:
        """Horizontal distance of the task object from its goal, in cm."""
        return float(trials.object_goal_distance(self.state) * 100)


@dataclasses.dataclass
class EpisodeResult:
    """One episode of :func:`run_episode`.

    Attributes:
      actions: f32[calls, T, A], the chunk of each actor call (the last may stop part-way).
      success: whether the task object ended on / in its goal.
      steps: control steps executed.
      object_goal_cm: final horizontal distance of the task object from its goal, in cm.
    """

    actions: np.ndarray
    success: bool
    steps: int
    object_goal_cm: float
    reports: list  # per call: the BYOVLA report dict (or None)

    def outcome(self) -> str:
        """The one-line summary the robot client prints (success, steps, calls, distance)."""
        return (
            f"outcome: success={self.success} steps={self.steps} calls={len(self.actions)} "
            f"object_goal_cm={self.object_goal_cm:.3f}"
        )


def run_episode(robot: KitchenetteRobot, actor) -> EpisodeResult:
    """Closed loop: ``actor(t, observation) -> (actions f32[T, A], report)`` until done."""
    chunks, reports = [], []
    for t in range(robot.max_steps):  # every call executes at least one action
        if robot.done:
            break
        actions, report = actor(t, robot)
        actions = np.asarray(actions, np.float32)
        chunks.append(actions)
        reports.append(report)
        robot.execute(actions)
    return EpisodeResult(
        np.stack(chunks), robot.success, robot.steps, robot.object_goal_cm(), reports
    )


def remote_actor(client, seed: int, retry: retrying.Retry | None = None, say=print):
    """Each step through an openpi client; the first observation starts the episode. With
    ``retry``, a step the server could not answer because its policy is unavailable is sent
    again (``serving.retry.infer``, one line to ``say`` per failure); without, the client's
    error is raised."""

    def act(t: int, robot: KitchenetteRobot):
        obs = robot.observation()
        if t == 0:
            obs[wire.EPISODE_START], obs[wire.SEED] = True, seed
        if retry is None:
            reply = client.infer(obs)
        else:
            reply = retrying.infer(client, obs, retry, what=f"call {t}", say=say)
        return reply["actions"], reply.get("byovla")

    return act


def in_process_actor(spec: ByovlaSpec | None, policy, seed: int):
    """The same episode without a server: ``Byovla`` with the simulator oracle (the robot's
    oracle settings), which reads the state each frame carries."""
    wrapper = None

    def act(t: int, robot: KitchenetteRobot):
        nonlocal wrapper
        frame = robot.frame()
        key = step_key(seed, t)
        if spec is None:
            if t == 0:
                policy.reset()
            image = np.asarray(frame)[None]
            out = np.asarray(policy.sample_actions(key, image, robot.instruction, 1))
            return out[0, 0], None
        if t == 0:
            wrapper = spec.wrap(policy, OracleLocalizer(robot.oracle.config))
        actions, _, report = wrapper.act(key, frame, robot.instruction, 1)
        return actions[0], report.to_dict()

    return act
