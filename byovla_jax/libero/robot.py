"""A LIBERO episode as a robot: what an openpi LIBERO client sends, and the actions it runs.

    robot = LiberoRobot(Trial("libero_object", 0, seed=3), max_steps=40)
    obs = robot.observation()   # {"observation/image", "observation/state", "prompt",
                                #  "regions"}: the agentview frame, 8 proprio values,
                                # the instruction, the oracle's task-irrelevant regions
    robot.execute(actions)      # f32[T, 7] open loop; stops at success or max_steps

``serving.robot.run_episode`` drives it through a policy server (``remote_actor``) or in
process (``in_process_actor``: BYOVLA with LIBERO's oracle localizer, which reads the truth
each ``frame()`` carries); ``experiments/robot_client_libero.py`` is the command line.

A protocol trial's robot is ``LiberoRobot.of_trial(split, condition, trial)``: the
simulator's scene (``Libero.scene``) with the nominal task's instruction, as in the table.
The frame is the protocol's (agentview, ``protocol.FRAME_SIZE`` px, upright); the state is
LIBERO's usual 8 values (end-effector position, axis-angle, the two finger joints), which
openpi's LIBERO policies read and a policy without proprioception ignores.
"""

from __future__ import annotations

import numpy as np

from byovla_jax.libero import protocol
from byovla_jax.libero.environment import ORACLE, OracleLocalizer
from byovla_jax.libero.vector import LiberoBatch, Trial
from byovla_jax.serving import wire
from byovla_jax.serving.robot import execute_chunk
from byovla_jax.types import annotate

OBS_STATE = "observation/state"  # openpi's LIBERO examples send the 8 proprio values here


class LiberoRobot:
    """One LIBERO episode seen as a robot (unbatched).

    Args:
      scene: the episode's scene (suite, task, bundled initial state or sampler seed).
      instruction: what the robot asks for (None: the scene's own task's instruction).
      max_steps: control steps before giving up (None: the suite's horizon).
      size: frame side in pixels.
      send_regions: send the oracle's task-irrelevant regions with each observation.
      control_hz: execute actions at this rate, as a real robot (0: as fast as possible).
      batch: a ``LiberoBatch`` to reuse (its environments are kept by task), or None.
    """

    def __init__(
        self,
        scene: Trial,
        *,
        instruction: str | None = None,
        max_steps: int | None = None,
        size: int = protocol.FRAME_SIZE,
        send_regions: bool = True,
        control_hz: float = 0.0,
        batch: LiberoBatch | None = None,
    ):
        if max_steps is not None and max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if not control_hz >= 0:
            raise ValueError(f"control_hz must be >= 0, got {control_hz}")
        self.batch = batch or LiberoBatch(image_size=size)
        self.batch.reset([scene])
        self.env = self.batch.envs[0]
        self.scene = scene
        self.instruction = instruction or self.env.task.instruction
        self.max_steps = int(max_steps or self.env.task.horizon)
        self.send_regions = send_regions
        self.period_s = 1.0 / control_hz if control_hz else 0.0
        self.steps, self.success = 0, bool(self.env.success)

    @classmethod
    def of_trial(cls, split: str, condition: str, trial: int, **options) -> LiberoRobot:
        """The robot of the protocol's trial ``trial`` of ``split`` in ``condition``."""
        from byovla_jax.libero.simulator import LIBERO

        scene = LIBERO.scene(split, condition, trial)
        return cls(scene, instruction=LIBERO.instruction_of(trial), **options)

    @property
    def done(self) -> bool:
        """The task succeeded (LIBERO's own check) or ``max_steps`` were executed."""
        return self.success or self.steps >= self.max_steps or self.env.done

    def frame(self) -> np.ndarray:
        """The uint8[H, W, 3] agentview frame now, carrying its env, MuJoCo state, regions
        and LIBERO's oracle (``types.frame_info``: what the oracle parts read)."""
        image = self.env.render()
        state = np.asarray(self.env.sim.get_state().flatten(), np.float64)
        return annotate(image, env=self.env, state=state, regions=self.env.regions(), oracle=ORACLE)

    def localizer(self) -> OracleLocalizer:
        """LIBERO's oracle localizer (objects, fixtures and backgrounds not the goal's)."""
        return OracleLocalizer(include_backgrounds=True)

    def observation(self) -> dict:
        """What the robot sends a policy server: the frame, the proprio state, the prompt
        and (``send_regions``) the oracle's task-irrelevant regions on the frame."""
        frame = self.frame()
        obs = {
            wire.OBS_IMAGE: np.asarray(frame),
            OBS_STATE: self.env.proprio(),
            wire.PROMPT: self.instruction,
        }
        if self.send_regions:
            regions = self.localizer().localize(frame, self.instruction)
            obs[wire.REGIONS] = wire.regions_to_wire(regions)
        return obs

    def execute(self, actions) -> None:
        """Runs a chunk f32[T, 7] open loop, each step taking at least ``1 / control_hz`` s;
        stops at success or ``max_steps``."""
        execute_chunk(self, actions, self._step, self.period_s)

    def _step(self, action) -> None:
        self.env.step(action)
        self.steps += 1
        self.success = bool(self.env.success)

    def measures(self) -> dict[str, float]:
        """What an episode's outcome line reports beside success and steps: nothing more
        (LIBERO's check is the outcome)."""
        return {}

    def close(self) -> None:
        """Closes the environments of this robot's batch."""
        self.batch.close()
