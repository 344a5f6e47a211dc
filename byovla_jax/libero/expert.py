"""A scripted pick-and-place expert for LIBERO, reading the simulator's true poses.

It takes the tasks whose BDDL goal is one predicate ``(In obj region)`` or ``(On obj
target)``, and is made for libero_object ("put X in the basket": 200 of 200 sampled scenes,
20 per task). On libero_spatial (the bowl held by its rim) it solves 123 of 200: tasks 4
(the drawer), 5 and 7 fail, and there the bowl often slides off the ramekin or the stove
before the robot moves (task 5 even from bundled initial state 0).

Each step it reads the object's collision-geometry box and the target's position from
MuJoCo, and drives the end effector through phases:

    above -> descend -> close -> lift -> over -> lower -> release -> retreat -> idle

with a proportional controller on LIBERO's OSC_POSE actions (position deltas of up to
5 cm per unit action, axis-angle deltas of 0.5 rad per unit), holding the gripper's
starting orientation turned by the grasp's yaw (``grasp.plan_grasp``: fingers across a
box's short side, the hand clear of tall neighbours). The object is lowered into the
target, not dropped from above it: LIBERO's ``In`` asks for the object's origin inside
the basket's contain box, ``On`` for contact and the centres within 3 cm. The fingertips
(robosuite's grip site) close at ``grasp_depth`` below the object's top, or lower on a
short object; a lift that leaves the object behind goes back to ``above`` (``retries``).
The episode usually ends before the release: LIBERO's check holds once the object is in.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from byovla_jax.libero.backend import require_mujoco
from byovla_jax.libero.grasp import geom_box, is_rim_grasp, plan_grasp, yaw_matrix

# A moving phase that times out (fingers on the floor, an object in the way) goes on.
NEXT = {"above": "descend", "descend": "close", "over": "lower"}  # lift checks its grasp
NEXT |= {"lower": "release", "retreat": "idle"}
POS_SCALE = 0.05  # metres per unit position action (robosuite OSC_POSE output_max)
ROT_SCALE = 0.5  # radians per unit rotation action


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    """The expert's distances (metres) and timings (control steps)."""

    clearance: float = 0.10  # above the object's top before descending
    grasp_depth: float = 0.035  # fingertips this far below the object's top
    rim_depth: float = 0.02  # ... or below a bowl's rim
    carry_margin: float = 0.06  # the object's bottom this far above the target's top
    place_height: float = 0.02  # lower until the object's bottom is this far above the target's
    tolerance: float = 0.01  # a waypoint is reached within this distance
    close_steps: int = 12
    release_steps: int = 10
    phase_steps: int = 40  # a moving phase that has not arrived by then goes on regardless
    held_height: float = 0.02  # lifted at least this much: the object is in the hand
    retries: int = 2  # grasps tried again after a lift that left the object behind
    gain: float = 1.5


def _rotation_error(goal: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle (world frame) that turns ``current`` into ``goal`` (3x3 matrices)."""
    mujoco = require_mujoco()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (goal @ current.T).reshape(9))
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


class PickPlaceExpert:
    """Actions for one episode of a pick-and-place LIBERO task (build one per episode).

    Args:
      env: a reset ``LiberoEnv``.
      config: the expert's distances and timings (default ``ExpertConfig()``).
    """

    def __init__(self, env, config: ExpertConfig | None = None):
        self.env = env
        self.config = config or ExpertConfig()
        inner = env.inner
        goal = inner.parsed_problem["goal_state"]
        if len(goal) != 1 or goal[0][0] not in ("in", "on"):
            raise ValueError(f"{env.task.name}: the expert needs one In/On goal, got {goal}")
        self.predicate, self.obj, self.target = goal[0]
        self._obj_geoms = self._collision_geoms(self.obj)
        self._rim = is_rim_grasp(env.model, env.data, self._obj_geoms)
        owner = self.target if self.predicate == "on" else self._owner(self.target)
        self._target_geoms = self._collision_geoms(owner)
        robot = inner.robots[0]
        self._eef_site = robot.eef_site_id
        start = env.data.site_xmat[self._eef_site].reshape(3, 3).copy()
        turn, self._grasp_offset = self._plan()
        self._goal_rot = yaw_matrix(turn) @ start
        self._rest_z = geom_box(env.model, env.data, self._obj_geoms)[0][2]
        self._retries = 0
        self._advance("above")

    def _plan(self) -> tuple[float, np.ndarray]:
        """The grasp's yaw and xy offset from the object's centre (``grasp.plan_grasp``)."""
        m, d = self.env.model, self.env.data
        j = m.joint("gripper0_finger_joint1").id
        fingers = (d.xmat[m.jnt_bodyid[j]].reshape(3, 3) @ m.jnt_axis[j])[:2]  # slide axis
        fingers = fingers / np.linalg.norm(fingers)
        others = [n for n in self.env.inner.objects_dict if n != self.obj]
        obstacles = [self._collision_geoms(n) for n in others]
        lo, hi = geom_box(m, d, self._obj_geoms)
        grasp_z = self._grasp_z(lo, hi)
        return plan_grasp(m, d, self._obj_geoms, obstacles, fingers, grasp_z)

    def _grasp_z(self, lo: np.ndarray, hi: np.ndarray) -> float:
        """The grip site's height at the grasp: ``grasp_depth`` below the top, or lower
        for short objects (at 40% of their height); ``rim_depth`` below a bowl's rim."""
        if self._rim:
            return hi[2] - self.config.rim_depth
        return max(hi[2] - self.config.grasp_depth, lo[2] + 0.4 * (hi[2] - lo[2]))

    def _owner(self, site: str) -> str:
        names = [n for n in self.env.inner.objects_dict if site.startswith(n + "_")]
        return max(names, key=len)

    def _collision_geoms(self, instance: str) -> np.ndarray:
        m = self.env.model
        root = self.env.inner.obj_body_id[instance]
        mine = m.body_rootid[m.geom_bodyid] == m.body_rootid[root]
        return np.flatnonzero(mine & (m.geom_contype | m.geom_conaffinity > 0))

    def _target_point(self) -> np.ndarray:
        d = self.env.data
        if self.predicate == "in":
            return self.env.sim.data.get_site_xpos(self.target).copy()
        return d.xpos[self.env.inner.obj_body_id[self.target]].copy()

    def _move(self, target: np.ndarray, gripper: float) -> np.ndarray:
        d = self.env.data
        eef = d.site_xpos[self._eef_site]
        rot = d.site_xmat[self._eef_site].reshape(3, 3)
        pos = np.clip(self.config.gain * (target - eef) / POS_SCALE, -1, 1)
        ori = np.clip(_rotation_error(self._goal_rot, rot) / ROT_SCALE, -1, 1)
        return np.concatenate([pos, ori, [gripper]])

    def _reached(self, target: np.ndarray) -> bool:
        eef = self.env.data.site_xpos[self._eef_site]
        return bool(np.linalg.norm(target - eef) < self.config.tolerance)

    def act(self) -> np.ndarray:
        """The action float[7] for the current state (advances the phase)."""
        c, m, d = self.config, self.env.model, self.env.data
        lo, hi = geom_box(m, d, self._obj_geoms)
        centre = (lo + hi) / 2
        eef = d.site_xpos[self._eef_site].copy()
        t_lo, t_hi = geom_box(m, d, self._target_geoms)
        grasp_z = self._grasp_z(lo, hi)
        carry_z = t_hi[2] + c.carry_margin + (eef[2] - lo[2])
        phase = self.phase
        action = getattr(self, f"_{phase}")(centre, hi, lo, eef, grasp_z, carry_z, t_lo)
        self._steps += 1
        if self.phase == phase and phase in NEXT and self._steps > c.phase_steps:
            self._advance(NEXT[phase])
        return action

    def _hold(self, point: np.ndarray) -> np.ndarray:
        """The phase's fixed waypoint, set to ``point`` on its first step."""
        if self._waypoint is None:
            self._waypoint = np.array(point, np.float64)
        return self._waypoint

    def _advance(self, phase: str) -> None:
        self.phase, self._count, self._waypoint, self._steps = phase, 0, None, 0

    def _above(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        x, y = centre[:2] + self._grasp_offset
        goal = np.array([x, y, hi[2] + self.config.clearance])
        if self._reached(goal):
            self._advance("descend")
        return self._move(goal, -1.0)

    def _descend(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        x, y = centre[:2] + self._grasp_offset
        goal = np.array([x, y, grasp_z])
        if self._reached(goal):
            self._advance("close")
        return self._move(goal, -1.0)

    def _close(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        goal = self._hold(eef)
        self._count += 1
        if self._count >= self.config.close_steps:
            self._advance("lift")
        return self._move(goal, 1.0)

    def _lift(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        goal = self._hold(np.array([eef[0], eef[1], carry_z]))
        if self._reached(goal) or self._steps >= self.config.phase_steps:
            held = lo[2] > self._rest_z + self.config.held_height
            retry = not held and self._retries < self.config.retries
            self._retries += retry
            self._advance("over" if held or not retry else "above")
            return self._move(goal, 1.0 if held or not retry else -1.0)
        return self._move(goal, 1.0)

    def _over(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        point = self._target_point()
        goal = np.array([point[0] + eef[0] - centre[0], point[1] + eef[1] - centre[1], carry_z])
        if self._reached(goal):
            self._advance("lower")
        return self._move(goal, 1.0)

    def _lower(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        point = self._target_point()
        drop = lo[2] - (t_lo[2] + self.config.place_height)  # how far the object may go down
        goal = np.array(
            [point[0] + eef[0] - centre[0], point[1] + eef[1] - centre[1], eef[2] - drop]
        )
        if drop < self.config.tolerance:
            self._advance("release")
        return self._move(goal, 1.0)

    def _release(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        goal = self._hold(eef)
        self._count += 1
        if self._count >= self.config.release_steps:
            self._advance("retreat")
        return self._move(goal, -1.0)

    def _retreat(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        goal = self._hold(eef + np.array([0.0, 0.0, 0.1]))
        if self._reached(goal):
            self._advance("idle")
        return self._move(goal, -1.0)

    def _idle(self, centre, hi, lo, eef, grasp_z, carry_z, t_lo):
        return self._move(self._hold(eef), -1.0)


def run_expert(env, seed: int, config: ExpertConfig | None = None) -> tuple[bool, int]:
    """The expert on the scene the placement sampler draws from ``seed``, without frames.

    Returns:
      (LIBERO's success, control steps taken).
    """
    env.reset(seed=seed)
    expert = PickPlaceExpert(env, config)
    while not env.done:
        env.step(expert.act())
    return env.success, env.t
