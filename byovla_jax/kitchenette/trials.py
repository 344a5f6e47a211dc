"""A trial's scene: the one place where "reset trial i of a split" is written.

    state = trial_state("evaluation", 17, seed=0, condition="objects")   # one State
    states = trial_states("evaluation", [1, 3], 0, "objects")            # a State of [2] arrays

Trial ``i`` of run ``seed`` in ``split`` (the protocol's disjoint seed ranges) is task
``i % len(TASKS)`` with root key ``protocol.episode_keys(split, [i], seed)[0]``, that is
``jax.random.key(protocol.episode_seed(split, i, seed))``. Its state at reset is
``episode_state(root, task, condition)``: the condition's scene drawn from the root key
(``protocol.sample_scene``) and ``env.reset`` with the same root key, so every condition
shares the trial's base scene and adds only its distraction. The root key's other streams
are the trial's policy and edit noise (``named_key(root, "policy")`` / ``"edit"``).

Who uses which convention:

* the evaluation (``evaluation.py``) and the removal analysis (``removal.py``):
  ``trial_states`` / ``trial_state``;
* the simulated robot (``robot.py``) is given the integer episode seed, ``seed =
  protocol.episode_seed(split, i, run)`` (what a robot client sends), and the task, and
  uses ``root_state(seed, task, condition)``, the episode of root key
  ``jax.random.key(seed)``: with task ``i % 2`` that is trial i's state;
* the sweep's frame source (``frames.py``) with a protocol split uses ``trial_state``
  (``condition="training"`` draws the scene from the training distribution,
  ``protocol.training_scene``, still reset with the root key); with no split its frames are
  not protocol trials: scene and reset keys split from ``fold_in(key(seed), e)`` (see there);
* the training demos (``training.py``) draw the scene and the reset from the named streams
  ``"scene"`` and ``"reset"`` of a train-split root key (the shipped checkpoint's data).

``episode_state`` is pure and vmappable; every path gives bit-identical states (tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol

# The training distribution as a "condition" of ``episode_state`` (not an evaluation condition).
TRAINING = "training"
SCENE_KINDS = (*protocol.CONDITIONS, TRAINING)


def trial_task(index: int) -> int:
    """The task of trial ``index``: the trials alternate the tasks."""
    return int(index) % len(cat.TASKS)


def trial_keys(split: str, indices: Sequence[int], seed: int = 0) -> jax.Array:
    """Root keys [N] of trials ``indices`` of run ``seed`` in ``split`` (range-checked)."""
    return protocol.episode_keys(split, [int(i) for i in indices], seed)


def episode_scene(root: jax.Array, task, condition: str) -> env.Scene:
    """The scene of ``condition`` (or ``TRAINING``) drawn from root key ``root``."""
    if condition == TRAINING:
        return protocol.training_scene(root, task)
    return protocol.sample_scene(root, task, condition)


def episode_state(root: jax.Array, task, condition: str) -> env.State:
    """The state at reset of the episode with root key ``root`` (vmappable over root, task).

    The scene comes from ``root`` (``episode_scene``) and ``env.reset`` uses the same key.
    """
    if condition not in SCENE_KINDS:
        raise ValueError(f"unknown condition {condition!r}; known: {', '.join(SCENE_KINDS)}")
    return env.reset(root, episode_scene(root, task, condition))


_episode_state = jax.jit(episode_state, static_argnums=2)
_episode_states = jax.jit(jax.vmap(episode_state, in_axes=(0, 0, None)), static_argnums=2)


def root_state(seed: int, task: int, condition: str) -> env.State:
    """``episode_state`` of root key ``jax.random.key(seed)`` (an integer episode seed)."""
    return _episode_state(jax.random.key(int(seed)), int(task), condition)


def trial_state(split: str, index: int, seed: int = 0, condition: str = "nominal") -> env.State:
    """The state at reset of trial ``index`` of run ``seed`` in ``split`` (unbatched)."""
    return root_state(protocol.episode_seed(split, index, seed), trial_task(index), condition)


def trial_states(split: str, indices: Sequence[int], seed: int, condition: str) -> env.State:
    """``trial_state`` of every trial in ``indices``, batched (a State of [N] arrays)."""
    if not len(indices):
        raise ValueError("trial_states needs at least one trial index")
    tasks = jnp.asarray([trial_task(i) for i in indices], jnp.int32)
    return _episode_states(trial_keys(split, indices, seed), tasks, condition)


def object_goal_distance(state: env.State) -> np.ndarray:
    """Horizontal distance (m) of the task object from its goal; f32[...] for a batch of states.

    ``state`` is a host or device State, unbatched or batched (leading axes).
    """
    task = np.asarray(state.scene.task)
    obj = np.asarray([t.object_slot for t in cat.TASKS])[task]
    goal = np.asarray([t.goal_slot for t in cat.TASKS])[task]
    pos = np.asarray(state.obj_pos)[..., :2]
    o = np.take_along_axis(pos, obj[..., None, None], axis=-2)[..., 0, :]
    g = np.take_along_axis(pos, goal[..., None, None], axis=-2)[..., 0, :]
    return np.linalg.norm(o - g, axis=-1)
