"""One LIBERO task on one MuJoCo simulation, rendered only when a policy asks.

    LiberoEnv(task_spec("libero_object", 0))     makes the robosuite environment (~12-20 s)
      .reset(init_state=i) | .reset(seed=s)      a bundled initial state (evaluation) or a
                                                 scene from LIBERO's placement sampler
                                                 (training), then ``settle_steps`` no-op
                                                 steps while objects come to rest
      .step(action)                              one 20 Hz control step, float[7]: OSC_POSE
                                                 deltas in [-1, 1] and the gripper (-1 open,
                                                 +1 close), as LIBERO's datasets have them
      .render() / .proprio()                     the frame, uint8[H, W, 3], and the state
      .regions() / .render_without(keys)         named masks, and the oracle's edit
      .success / .done                           LIBERO's own goal check; the horizon

Frames are the agentview camera as LIBERO users see them: upright (robosuite's raw
``agentview_image`` is upside down; ``render()`` equals its ``[::-1]`` bit for bit). The
OpenVLA / openpi convention, rotated by 180 degrees, is ``render()[:, ::-1]``.
The proprioception is openpi's LIBERO state: end-effector position (3, metres), its
orientation as an axis-angle (3, radians) and the two finger joints (2, metres).
Seeding a sampled scene seeds NumPy's global generator, which LIBERO's samplers draw from.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from byovla_jax.libero import scene
from byovla_jax.libero.backend import gl_renderer, require_libero, require_mujoco
from byovla_jax.libero.suites import TaskSpec, init_states

SETTLE_STEPS = 10
SETTLE_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], np.float64)  # still, gripper open


def _quat_to_axis_angle(quat_xyzw: np.ndarray) -> np.ndarray:
    """robosuite's (x, y, z, w) quaternion as an axis-angle vector (radians)."""
    q = np.asarray(quat_xyzw, np.float64)
    w = np.clip(q[3], -1.0, 1.0)
    s = np.sqrt(max(1.0 - w * w, 0.0))
    if s < 1e-8:
        return np.zeros(3)
    return q[:3] * (2.0 * np.arccos(w) / s)


class LiberoEnv:
    """One LIBERO task, stepped on the host, rendered at policy calls.

    Args:
      task: the task (``suites.task_spec``).
      image_size: side of the square frames in pixels.
      camera: the MuJoCo camera ("agentview"; "robot0_eye_in_hand" for the wrist).
      settle_steps: no-op control steps after each reset.
    """

    def __init__(
        self,
        task: TaskSpec,
        *,
        image_size: int = 128,
        camera: str = "agentview",
        settle_steps: int = SETTLE_STEPS,
    ):
        require_libero()
        from libero.libero.envs.env_wrapper import ControlEnv

        self.task = task
        self.image_size = int(image_size)
        self.camera = camera
        self.settle_steps = int(settle_steps)
        self._env = ControlEnv(  # OffScreenRenderEnv would add robosuite's own renderer
            bddl_file_name=task.bddl_file,
            use_camera_obs=False,
            has_offscreen_renderer=False,  # frames come from our renderer, on demand
            hard_reset=False,  # keeps one MjModel, so the renderer stays valid
            ignore_done=True,
            horizon=10 * task.horizon + 1000,  # the episode's end is ours (``done``)
        )
        self.sim = self._env.env.sim
        self.model = self.sim.model._model
        self.data = self.sim.data._data
        mujoco = require_mujoco()
        self._renderer = gl_renderer(self.model, self.image_size, self.image_size)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[0] = 0  # robosuite hides collision geoms (group 0)
        self._seg_option = mujoco.MjvOption()
        self._seg_option.geomgroup[0] = 0
        self._seg_option.sitegroup[:] = 0  # invisible sites would cover pixels
        self.region_infos = scene.scene_regions(self.model, self._env.env.parsed_problem)
        self._lut = scene.region_lookup(self.model, self.region_infos)
        floor = [r for r in self.region_infos if r.key == "floor"]
        self.floor_look = scene.SurfaceLook(self.model, floor[0]) if floor else None
        self._init_states: np.ndarray | None = None
        self._obs: dict[str, np.ndarray] = {}
        self.t = 0
        self.success = False

    @property
    def inner(self):
        """The LIBERO (robosuite) environment itself: the simulator's truths for an expert."""
        return self._env.env

    @property
    def done(self) -> bool:
        """The episode is over: LIBERO's goal check holds or the horizon is reached."""
        return self.success or self.t >= self.task.horizon

    def reset(self, init_state: int | None = None, seed: int | None = None, floor=None) -> None:
        """Starts an episode: bundled initial state ``init_state``, or a sampled scene.

        Args:
          init_state: index into the task's bundled initial states (the evaluation
            scenes); None samples a scene with LIBERO's placement sampler.
          seed: seeds the sampler (NumPy's global generator) when sampling.
          floor: the floor's colour for this episode, float[4] RGBA in [0, 1], untextured
            (None: its nominal texture).
        """
        if self.floor_look is None:
            if floor is not None:
                raise ValueError(f"{self.task.name} has no floor to recolour")
        else:
            self.floor_look.set(floor)
        if seed is not None:
            np.random.seed(seed)
        self._obs = self._env.reset()
        if init_state is not None:
            if self._init_states is None:
                self._init_states = init_states(self.task.suite, self.task.task_id)
            self._obs = self._env.set_init_state(self._init_states[init_state])
        for _ in range(self.settle_steps):
            self._obs = self._env.step(SETTLE_ACTION)[0]
        self.t = 0
        self.success = bool(self._env.check_success())

    def step(self, action: np.ndarray) -> bool:
        """One control step with ``action`` float[7]; returns ``done``.

        A step after ``done`` raises: a batch freezes its finished episodes instead.
        """
        if self.done:
            raise RuntimeError(f"{self.task.name}: step after the episode ended (t={self.t})")
        self._obs = self._env.step(np.asarray(action, np.float64))[0]
        self.t += 1
        self.success = bool(self._env.check_success())
        return self.done

    def render(self) -> np.ndarray:
        """The camera's frame now, uint8[H, W, 3] RGB, upright."""
        self._renderer.update_scene(self.data, camera=self.camera, scene_option=self._option)
        return self._renderer.render().copy()

    def render_without(self, keys: Sequence[str]) -> np.ndarray:
        """The oracle's edit: this state re-rendered with the regions ``keys`` absent."""
        by_key = {r.key: r for r in self.region_infos}
        unknown = [k for k in keys if k not in by_key]
        if unknown:
            raise KeyError(f"no regions {unknown} in {self.task.name} (has {sorted(by_key)})")
        with scene.hidden(self.model, [by_key[k] for k in keys]):
            return self.render()

    @property
    def floor_changed(self) -> bool:
        """The floor does not have its nominal look this episode."""
        return self.floor_look is not None and self.floor_look.changed

    def render_nominal_floor(self) -> np.ndarray:
        """The oracle's background edit: this state re-rendered with the nominal floor."""
        if self.floor_look is None:
            return self.render()
        with self.floor_look.nominal():
            return self.render()

    def segmentation(self) -> np.ndarray:
        """int32[H, W, 2]: per pixel (object id, object type), -1 where nothing is drawn."""
        r = self._renderer
        r.enable_segmentation_rendering()
        try:
            r.update_scene(self.data, camera=self.camera, scene_option=self._seg_option)
            return r.render().copy()
        finally:
            r.disable_segmentation_rendering()

    def regions(self) -> list[scene.SceneRegion]:
        """The scene's regions visible on the current frame, each with its bool[H, W] mask."""
        all_masks = scene.masks(self.segmentation(), self._lut, len(self.region_infos))
        return [
            scene.SceneRegion(info, m)
            for info, m in zip(self.region_infos, all_masks, strict=True)
            if m.any()
        ]

    def proprio(self) -> np.ndarray:
        """float32[8]: end-effector position, axis-angle orientation, finger joints."""
        obs = self._obs
        parts = (
            obs["robot0_eef_pos"],
            _quat_to_axis_angle(obs["robot0_eef_quat"]),
            obs["robot0_gripper_qpos"],
        )
        return np.concatenate(parts).astype(np.float32)

    def close(self) -> None:
        """Frees the renderer and the simulation (MuJoCo's EGL context complains when it is
        left to the interpreter's teardown)."""
        self._renderer.close()
        self._env.close()
