"""Kinematic dynamics of the kitchenette: reset, step, success (pure JAX, vmappable).

A ``Scene`` says *what* is in an episode (task, which distractor slots are present,
background variants; ``byovla_jax.kitchenette.protocol`` samples them); ``reset(key, scene)``
decides *where* (task object jittered 1-3 cm around its nominal spot, distractors placed
off the robot's path, lighting jitter; every draw from its own named stream of ``key``, so
one key gives one base scene whatever distractions the scene adds) and returns a
``State``. ``step(state, action)`` applies one Bridge action
``(dx, dy, dz, droll, dpitch, dyaw, gripper)``: translations in metres (clipped to
``MAX_STEP`` per axis), rotations ignored (the gripper stays vertical), gripper open
when ``action[6] >= GRIPPER_OPEN_THRESHOLD``. Closing the fingers next to a graspable
object at grasp height picks it up; it then moves with the gripper; opening drops it
on whatever is below (the goal when it lies over it). ``success`` = the task object is
released on / in its goal.

Everything is a function of arrays only, so ``jax.vmap(reset)``, ``jax.vmap(step)``
batch over episodes and ``jax.lax.scan`` rolls an episode out.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.rng import named_keys

# Shape aliases (N = NUM_OBJECTS slots, T = steps).
IntScalar = Int[Array, ""]
BoolScalar = Bool[Array, ""]
BoolSlots = Bool[Array, "N"]
FloatSlots = Float[Array, "N"]
SlotPositions = Float[Array, "N 3"]
Vec2 = Float[Array, "2"]
Vec3 = Float[Array, "3"]
Vec6 = Float[Array, "6"]
Action = Float[Array, "7"]
Actions = Float[Array, "T 7"]


GRIPPER_OPEN_THRESHOLD = 0.7
MAX_STEP = 0.02  # metres per axis per step; Bridge actions are about 1 cm
WORKSPACE_LO = np.array([-0.25, 0.0, 0.0], np.float32)
WORKSPACE_HI = np.array([0.25, 0.33, 0.20], np.float32)
GRIPPER_START = np.array([0.0, 0.07, 0.12], np.float32)
GRASP_RADIUS = 0.025  # horizontal distance gripper-object centre for a grasp
GRASP_CLEARANCE = 0.02  # fingertips at most this far above the object's top
CARRY_DEPTH = 0.012  # the held object's base hangs this far below the fingertips
COUNTER_X = (-0.30, 0.30)
COUNTER_Y = (0.0, 0.35)  # the back wall stands at y = COUNTER_Y[1]
SINK_BOX = (0.14, 0.30, 0.04, 0.30)  # x0, x1, y0, y1
STOVE_BOX = (-0.30, -0.13, 0.19, 0.35)
STOVE_BURNERS = ((-0.215, 0.235), (-0.215, 0.305))
# Nominal positions (x, y) of task objects and goals, per task.
NOMINAL_OBJECT_XY = np.array([[-0.09, 0.10], [-0.09, 0.10]], np.float32)
NOMINAL_GOAL_XY = np.array([[0.05, 0.20], [0.05, 0.20]], np.float32)
OBJECT_JITTER = (0.01, 0.03)  # task-object offset radius range (paper: 1-3 cm)
PLACE_CANDIDATES = 160
PATH_MARGIN = 0.03  # default ``Scene.path_margin`` (metres off the robot's path, + radius)
PLACE_AREA = (-0.27, 0.27, 0.02, 0.33)  # x0, x1, y0, y1: counter, stove and sink


class Scene(NamedTuple):
    """What an episode contains (arrays, so a batch of scenes is a Scene of arrays)."""

    task: IntScalar
    distractors: BoolSlots  # requested distractor slots (False for slots 0-3)
    wall_variant: IntScalar
    counter_variant: IntScalar
    # Distractors keep at least this far (plus their radius) off the robot's path.
    path_margin: Float[Array, ""] | float = PATH_MARGIN


class State(NamedTuple):
    """Full simulator state of one episode."""

    scene: Scene
    present: BoolSlots  # slots in the scene (task pair + placed distractors)
    obj_pos: SlotPositions  # base centre of each slot's footprint
    obj_yaw: FloatSlots
    gripper: Float[Array, 3]  # fingertip centre
    gripper_open: BoolScalar
    held: IntScalar  # slot held, -1 when none
    hold_offset: Float[Array, 2]  # object xy minus gripper xy at grasp time
    t: IntScalar
    light: Float[Array, 6]  # brightness, rgb tint (3), light azimuth, texture seed
    noise_key: Array  # uint32 key data for per-frame sensor noise (folded with t)


def make_scene(task: int, distractors=(), wall_variant: int = 0, counter_variant: int = 0) -> Scene:
    """A Scene from names or slot ids (host-side convenience).

    Args:
      task: index into ``catalogue.TASKS``.
      distractors: distractor kind names or slot ids.
      wall_variant, counter_variant: indices into the catalogue's variant tables.
    """
    if not 0 <= int(task) < len(cat.TASKS):
        raise ValueError(f"task must be in [0, {len(cat.TASKS)}), got {task}")
    if not 0 <= int(wall_variant) < len(cat.WALL_VARIANTS):
        raise ValueError(
            f"wall_variant must be in [0, {len(cat.WALL_VARIANTS)}), got {wall_variant}"
        )
    if not 0 <= int(counter_variant) < len(cat.COUNTER_VARIANTS):
        raise ValueError(
            f"counter_variant must be in [0, {len(cat.COUNTER_VARIANTS)}), got {counter_variant}"
        )
    mask = np.zeros(cat.NUM_OBJECTS, bool)
    for d in distractors:
        slot = cat.OBJECT_NAMES.index(d) if isinstance(d, str) and d in cat.OBJECT_NAMES else d
        if not isinstance(slot, (int, np.integer)) or int(slot) not in cat.DISTRACTOR_SLOTS:
            raise ValueError(
                f"unknown distractor {d!r}; known: {cat.OBJECT_NAMES[cat.NUM_TASK_SLOTS :]}"
            )
        mask[int(slot)] = True
    return Scene(
        jnp.int32(task),
        jnp.asarray(mask),
        jnp.int32(wall_variant),
        jnp.int32(counter_variant),
        jnp.float32(PATH_MARGIN),
    )


def _segment_distance(p, a, b):
    """Distance from points p [..., 2] to the segment a-b."""
    ab = b - a
    s = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab), 1e-9), 0.0, 1.0)
    return jnp.linalg.norm(p - (a + s[..., None] * ab), axis=-1)


def _task_pair_xy(k_obj, k_goal, task) -> tuple[Vec2, Vec2]:
    """Task object 1-3 cm from its nominal spot in a random direction; goal within +-5 mm."""
    k_r, k_a = named_keys(k_obj, "radius", "angle")
    r = jax.random.uniform(k_r, (), minval=OBJECT_JITTER[0], maxval=OBJECT_JITTER[1])
    ang = jax.random.uniform(k_a, (), maxval=2 * jnp.pi)
    obj_xy = jnp.asarray(NOMINAL_OBJECT_XY)[task] + r * jnp.stack([jnp.cos(ang), jnp.sin(ang)])
    goal_xy = jnp.asarray(NOMINAL_GOAL_XY)[task] + jax.random.uniform(
        k_goal, (2,), minval=-0.005, maxval=0.005
    )
    return obj_xy, goal_xy


def _place_distractors(k_place, scene: Scene, xy, present, obj_xy, goal_xy):
    """Each requested distractor at the first valid of ``PLACE_CANDIDATES`` uniform candidates:
    off the path (gripper start -> object -> goal) and clear of everything already placed,
    largest first (small kinds still find room between big ones). Returns (xy, present)."""
    radius = jnp.asarray(cat.kind_table()["radius"])
    start_xy = jnp.asarray(GRIPPER_START[:2])
    x0, x1, y0, y1 = PLACE_AREA
    order = jnp.asarray(sorted(cat.DISTRACTOR_SLOTS, key=lambda i: -cat.kind_table()["radius"][i]))

    def place(carry, inp):
        xy, present = carry
        slot, k = inp
        u = jax.random.uniform(k, (PLACE_CANDIDATES, 2))
        cand = jnp.stack([x0 + u[:, 0] * (x1 - x0), y0 + u[:, 1] * (y1 - y0)], -1)  # [C, 2]
        rad = radius[slot]
        path = jnp.minimum(
            _segment_distance(cand, start_xy, obj_xy), _segment_distance(cand, obj_xy, goal_xy)
        )
        d = jnp.linalg.norm(cand[:, None, :] - xy[None], axis=-1)  # [C, N]
        clear = jnp.all(~present[None] | (d > rad + radius[None] + 0.012), axis=1)
        inside = (
            (cand[:, 0] - rad > COUNTER_X[0])
            & (cand[:, 0] + rad < COUNTER_X[1])
            & (cand[:, 1] - rad > COUNTER_Y[0])
            & (cand[:, 1] + rad < COUNTER_Y[1])
        )
        valid = (path > rad + scene.path_margin) & clear & inside
        placed = scene.distractors[slot] & jnp.any(valid)
        xy = xy.at[slot].set(jnp.where(placed, cand[jnp.argmax(valid)], xy[slot]))
        return (xy, present.at[slot].set(placed)), None

    slot_keys = jax.vmap(lambda s: jax.random.fold_in(k_place, s))(order)
    (xy, present), _ = jax.lax.scan(place, (xy, present), (order, slot_keys))
    return xy, present


def _lighting(k_light) -> Vec6:
    """Brightness, rgb tint (3), light azimuth and texture seed of an episode."""
    kl = named_keys(k_light, "brightness", "tint", "azimuth", "texture")
    return jnp.concatenate(
        [
            jax.random.uniform(kl[0], (1,), minval=0.82, maxval=1.15),  # brightness
            jax.random.uniform(kl[1], (3,), minval=0.93, maxval=1.07),  # colour tint
            jax.random.uniform(kl[2], (1,), minval=-0.8, maxval=0.8),  # light azimuth
            jax.random.uniform(kl[3], (1,), maxval=100.0),  # texture seed
        ]
    )


def reset(key: jax.Array, scene: Scene) -> State:
    """Initial state of an episode: positions, orientations, lighting (vmappable)."""
    k_obj, k_goal, k_yaw, k_task_yaw, k_place, k_light, k_ep = named_keys(
        key, "task_pose", "goal_pose", "yaw", "task_yaw", "placement", "lighting", "camera_noise"
    )
    task = scene.task
    obj_slot = jnp.asarray([t.object_slot for t in cat.TASKS])[task]
    goal_slot = jnp.asarray([t.goal_slot for t in cat.TASKS])[task]
    slots = jnp.arange(cat.NUM_OBJECTS)
    obj_xy, goal_xy = _task_pair_xy(k_obj, k_goal, task)
    xy = jnp.zeros((cat.NUM_OBJECTS, 2)).at[obj_slot].set(obj_xy).at[goal_slot].set(goal_xy)
    present = (slots == obj_slot) | (slots == goal_slot)
    xy, present = _place_distractors(k_place, scene, xy, present, obj_xy, goal_xy)

    yaw = jax.random.uniform(k_yaw, (cat.NUM_OBJECTS,), minval=-jnp.pi, maxval=jnp.pi)
    # The task object lies roughly across the gripper's path (graspable side-on).
    yaw = yaw.at[obj_slot].set(jax.random.uniform(k_task_yaw, (), minval=-0.5, maxval=0.5))
    obj_pos = jnp.concatenate([xy, jnp.zeros((cat.NUM_OBJECTS, 1))], -1)
    return State(
        scene=scene,
        present=present,
        obj_pos=obj_pos,
        obj_yaw=yaw,
        gripper=jnp.asarray(GRIPPER_START),
        gripper_open=jnp.bool_(True),
        held=jnp.int32(-1),
        hold_offset=jnp.zeros(2),
        t=jnp.int32(0),
        light=_lighting(k_light),
        noise_key=jax.random.key_data(k_ep),
    )


def goal_slot_of(state: State) -> IntScalar:
    """The slot (index into ``catalogue.OBJECTS``) of the state's goal, int32[] (vmappable)."""
    return jnp.asarray([t.goal_slot for t in cat.TASKS])[state.scene.task]


def object_slot_of(state: State) -> IntScalar:
    """The slot (index into ``catalogue.OBJECTS``) of the state's task object, int32[]
    (vmappable)."""
    return jnp.asarray([t.object_slot for t in cat.TASKS])[state.scene.task]


def _over_goal(state: State, xy) -> BoolScalar:
    """Whether a point xy lies over the goal's usable area (plate face / pot interior)."""
    kt = cat.kind_table()
    g = goal_slot_of(state)
    frac = jnp.where(g == 3, jnp.asarray(kt["inner_frac"])[g], 0.85)
    return jnp.linalg.norm(xy - state.obj_pos[g, :2]) < frac * jnp.asarray(kt["radius"])[g]


def step(state: State, action: Float[Array, 7]) -> State:
    """One control step (vmappable). See the module docstring for the rules."""
    kt = cat.kind_table()
    action = jnp.asarray(action, jnp.float32)
    delta = jnp.clip(action[:3], -MAX_STEP, MAX_STEP)
    delta = jnp.where(jnp.isfinite(delta), delta, 0.0)
    gripper = jnp.clip(state.gripper + delta, WORKSPACE_LO, WORKSPACE_HI)
    want_open = action[6] >= GRIPPER_OPEN_THRESHOLD
    closing = state.gripper_open & ~want_open
    opening = ~state.gripper_open & want_open

    # Grasp: the closest graspable present object under the fingers at grasp height.
    height = jnp.asarray(kt["height"])
    d_xy = jnp.linalg.norm(state.obj_pos[:, :2] - gripper[None, :2], axis=-1)
    reach = (d_xy < GRASP_RADIUS) & (gripper[2] <= state.obj_pos[:, 2] + height + GRASP_CLEARANCE)
    cand = state.present & jnp.asarray(kt["graspable"]) & reach
    best = jnp.argmin(jnp.where(cand, d_xy, jnp.inf))
    grasp = closing & (state.held < 0) & jnp.any(cand)
    held = jnp.where(grasp, best, state.held)
    hold_offset = jnp.where(grasp, state.obj_pos[best, :2] - gripper[:2], state.hold_offset)

    # Carry: the held object follows the fingertips.
    carried_z = jnp.maximum(gripper[2] - CARRY_DEPTH, 0.0)
    carried = jnp.concatenate([gripper[:2] + hold_offset, carried_z[None]])
    # Release: drop onto the goal (its top / the pot's floor) or the counter.
    g = goal_slot_of(state)
    drop_z = jnp.where(g == 3, 0.012, height[g])
    rest_z = jnp.where(_over_goal(state, carried[:2]), drop_z, 0.0)
    release = opening & (held >= 0)
    dropped = carried.at[2].set(rest_z)
    new_pos_held = jnp.where(release, dropped, carried)
    slot_ids = jnp.arange(cat.NUM_OBJECTS)
    obj_pos = jnp.where(
        (slot_ids == held)[:, None] & (held >= 0), new_pos_held[None], state.obj_pos
    )
    held = jnp.where(release, -1, held)
    return state._replace(
        obj_pos=obj_pos,
        gripper=gripper,
        gripper_open=want_open,
        held=held,
        hold_offset=hold_offset,
        t=state.t + 1,
    )


def success(state: State) -> BoolScalar:
    """The task object rests released on (plate) / in (pot) its goal."""
    o = object_slot_of(state)
    p = state.obj_pos[o]
    return (state.held != o) & _over_goal(state, p[:2]) & (p[2] > 0.0)


def rollout(state: State, actions: Actions) -> State:
    """Applies a fixed action sequence (scan); returns the final state."""
    final, _ = jax.lax.scan(lambda s, a: (step(s, a), None), state, actions)
    return final
