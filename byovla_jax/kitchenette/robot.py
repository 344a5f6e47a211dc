"""The kitchenette as a robot: observations for a policy server, action chunks executed.

    robot = KitchenetteRobot(seed=0, task=0, condition="objects", max_steps=60)
    obs = robot.observation()        # {"observation/image", "prompt", "regions"} (oracle)
    robot.execute(actions)           # f32[T, A] open loop; stops at success or max_steps

Episodes are driven by :func:`run_episode` with one of two actors, so the only difference
between them is where the policy runs:

    remote_actor(client, seed)       every step through an openpi ``WebsocketClientPolicy``
                                     (the oracle's regions travel with the observation)
    in_process_actor(spec, policy, seed)
                                     ``Byovla`` + ``OracleLocalizer`` in this process (the
                                     kitchenette evaluation's wiring), step keys
                                     ``session.step_key(seed, t)`` as the server uses them

The scene of (seed, task, condition) is the evaluation's: root key ``k = key(seed)``,
``sim.protocol.sample_scene(k, task, condition)`` and ``env.reset(k, scene)``, so seed
``wire.episode_seed("evaluation", i)`` with task ``i % 2`` gives evaluation trial i's
scene (the policy's keys are the server's ``step_key``, not the evaluation's).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from byovla_jax.serving import wire
from byovla_jax.serving.session import ByovlaSpec, step_key
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render
from byovla_jax.kitchenette import protocol as kitchen
from byovla_jax.kitchenette.oracle import OracleConfig, OracleLocalizer

CONDITIONS = kitchen.CONDITIONS


@functools.partial(jax.jit, static_argnums=(1, 2))
def _scene(key, task: int, condition: str):
    return env.reset(key, kitchen.sample_scene(key, task, condition))


_render = jax.jit(render.render_with_labels, static_argnums=1)
_step = jax.jit(lambda s, a: (lambda n: (n, env.success(n)))(env.step(s, a)))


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
    ):
        if condition not in CONDITIONS:
            raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
        if not 0 <= task < len(cat.TASKS):
            raise ValueError(f"task must be in [0, {len(cat.TASKS)}), got {task}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.state = _scene(jax.random.key(seed), task, condition)
        self.task, self.condition, self.size, self.max_steps = task, condition, size, max_steps
        self.instruction = cat.INSTRUCTIONS[task]
        self.oracle = OracleLocalizer(
            oracle or OracleConfig(), size=size
        )  # the robot's own perception
        self.send_regions = send_regions
        self.steps, self.success = 0, False

    @property
    def done(self) -> bool:
        return self.success or self.steps >= self.max_steps

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        """uint8[H, W, 3] camera image and int[H, W] labels of the current state."""
        image, labels = _render(self.state, self.size)
        return np.asarray(image), np.asarray(labels)

    def observation(self) -> dict:
        image, labels = self.frame()
        obs = {wire.OBS_IMAGE: image, wire.PROMPT: self.instruction}
        if self.send_regions:
            self.oracle.observe(self.state, labels)
            obs[wire.REGIONS] = wire.regions_to_wire(
                self.oracle.localize(image, self.instruction)
            )
        return obs

    def execute(self, actions) -> None:
        """Runs a chunk f32[T, A] open loop; stops at success or ``max_steps``."""
        actions = np.asarray(actions, np.float32)
        if actions.ndim != 2 or actions.shape[1] != 7:
            raise ValueError(f"expected an action chunk [T, 7], got shape {actions.shape}")
        for a in actions:
            if self.done:
                return
            self.state, ok = _step(self.state, a)
            self.steps += 1
            self.success = bool(ok)

    def object_goal_cm(self) -> float:
        o, g = cat.TASKS[self.task].object_slot, cat.TASKS[self.task].goal_slot
        pos = np.asarray(self.state.obj_pos)
        return float(np.linalg.norm(pos[o, :2] - pos[g, :2]) * 100)


@dataclasses.dataclass
class EpisodeResult:
    actions: np.ndarray  # f32[calls, T, A]
    success: bool
    steps: int
    object_goal_cm: float
    reports: list  # per call: the BYOVLA report dict (or None)

    def outcome(self) -> str:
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


def remote_actor(client, seed: int):
    """Each step through an openpi client; the first observation starts the episode."""

    def act(t: int, robot: KitchenetteRobot):
        obs = robot.observation()
        if t == 0:
            obs[wire.EPISODE_START], obs[wire.SEED] = True, seed
        reply = client.infer(obs)
        return reply["actions"], reply.get("byovla")

    return act


def in_process_actor(spec: ByovlaSpec | None, policy, seed: int):
    """The same episode without a server: ``Byovla`` with the simulator oracle."""
    wrapper = None

    def act(t: int, robot: KitchenetteRobot):
        nonlocal wrapper
        image, labels = robot.frame()
        key = step_key(seed, t)
        if spec is None:
            if t == 0:
                policy.reset()
            out = np.asarray(policy.sample_actions(key, image[None], robot.instruction, 1))
            return out[0, 0], None
        if t == 0:
            wrapper = spec.wrap(policy, OracleLocalizer(robot.oracle.config, size=robot.size))
        wrapper.localizer.observe(robot.state, labels)
        actions, _, report = wrapper.act(key, image, robot.instruction, 1)
        return actions[0], report.to_dict()

    return act
