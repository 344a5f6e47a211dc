"""A scripted pick-and-place expert: a stateless function of the simulator state.

The phase is read from the state (is the task object held? is it on the goal? is the
gripper above it?), so the expert needs no memory and is vmappable:

  approach at hover height -> descend to grasp height -> close -> lift and carry to
  above the goal -> descend -> open -> rise and wait.

Both descents are hysteretic (``_descend``): near its target the expert never climbs back,
so demonstrations recorded under execution noise carry no up/down label reversals.

Translations move straight toward the phase's target at up to ``speed`` per axis per
step (Bridge magnitudes, about 1 cm); ``noise_std`` adds Gaussian noise to the
translations (demonstrations for behaviour cloning are noisy, as teleoperation is).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env

HOVER_Z = 0.09
CARRY_Z = 0.10
ALIGN_TOL = 0.008  # horizontal offset under which a descent step is taken
COMMIT_RADIUS = 0.03  # within this of the target the expert never rises (descent zone)
GRASP_TOL = 0.015  # close the fingers when this well aligned and low enough
RELEASE_TOL = 0.02  # open over the goal when this well aligned and low enough
RELEASE_ABOVE_GOAL = 0.035


def _descend(grip, target_xy, target_z, ceiling_z):
    """Target of a hysteretic descent onto ``target_xy`` at ``target_z``.

    Far from the target (> ``COMMIT_RADIUS``) the expert travels at ``ceiling_z``. Inside
    that radius it never rises: it steps down while aligned within ``ALIGN_TOL`` and holds
    its height (never climbing back to the ceiling, nor up to ``target_z`` when noise took
    it lower) while it corrects a larger offset. The
    4 mm execution noise of the demonstrations moves the offset by about 4 mm per step, far
    less than ``COMMIT_RADIUS``, so a descent's labels never reverse.
    """
    dist = jnp.linalg.norm(target_xy - grip[:2])
    inside = dist < COMMIT_RADIUS
    down_z = jnp.minimum(jnp.where(dist < ALIGN_TOL, target_z, ceiling_z), grip[2])
    z = jnp.where(inside, down_z, ceiling_z)
    return jnp.concatenate([target_xy, z[None]]), dist


def expert_action(
    key: jax.Array, state: env.State, noise_std: float = 0.0, speed: float = 0.01
) -> env.Action:
    """One expert action (dx, dy, dz, 0, 0, 0, gripper) for ``state``."""
    kt = cat.kind_table()
    height = jnp.asarray(kt["height"])
    o, g_slot = env.object_slot_of(state), env.goal_slot_of(state)
    grip = state.gripper
    obj = state.obj_pos[o]
    goal = state.obj_pos[g_slot]
    holding = state.held == o
    done = env.success(state)

    # Not holding: approach, descend, close (re-open first after a missed grasp).
    grasp_z = obj[2] + 0.4 * height[o]
    approach_target, off = _descend(grip, obj[:2], grasp_z, jnp.float32(HOVER_Z))
    low_enough = grip[2] <= grasp_z + 0.004
    missed = ~state.gripper_open & (state.held < 0)
    # A missed grasp rises to hover height with open fingers before trying again.
    approach_target = jnp.where(
        missed, jnp.concatenate([grip[:2], jnp.float32(HOVER_Z)[None]]), approach_target
    )
    approach_open = jnp.where((off < GRASP_TOL) & low_enough & ~missed, 0.0, 1.0)

    # Holding: lift, carry over the goal, descend, open.
    over = goal[:2] - state.hold_offset
    release_z = goal[2] + height[g_slot] + RELEASE_ABOVE_GOAL
    carry_target, off_goal = _descend(grip, over, release_z, jnp.float32(CARRY_Z))
    # Rise before moving sideways so a lifted object clears its neighbours.
    lifting = (grip[2] < 0.05) & (off_goal >= COMMIT_RADIUS)
    carry_target = jnp.where(
        lifting, carry_target.at[:2].set(grip[:2] + 0.3 * (over - grip[:2])), carry_target
    )
    carry_open = jnp.where((off_goal < RELEASE_TOL) & (grip[2] <= release_z + 0.004), 1.0, 0.0)

    # Done: rise and wait with open fingers.
    done_target = jnp.concatenate([grip[:2], jnp.float32(CARRY_Z)[None]])

    target = jnp.where(done, done_target, jnp.where(holding, carry_target, approach_target))
    grip_cmd = jnp.where(done, 1.0, jnp.where(holding, carry_open, approach_open))
    move = jnp.clip(target - grip, -speed, speed)
    move = move + noise_std * jax.random.normal(key, (3,))
    return jnp.concatenate([move, jnp.zeros(3), grip_cmd[None]]).astype(jnp.float32)


def expert_rollout(key: jax.Array, state: env.State, num_steps: int, noise_std: float = 0.0):
    """Rolls the expert out; returns (final state, states [T], actions f32[T, 7]).

    ``states`` are the states *before* each action (the observations a demonstration
    pairs with its actions).
    """

    def body(s, k):
        a = expert_action(k, s, noise_std)
        return env.step(s, a), (s, a)

    final, (states, actions) = jax.lax.scan(body, state, jax.random.split(key, num_steps))
    return final, states, actions
