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

One derivation, every user: an episode is ``env.reset(reset_key, scene(scene_key))`` with
``(scene_key, reset_key) = reset_keys(root, layout)`` of one root key
``jax.random.key(episode_seed)``. The users differ only in the layout (kept: the committed
data depend on it):

* ``"trial"`` (scene and reset from the root key itself): the evaluation and the removal
  analysis (``trial_states`` / ``trial_state``, through ``environment.KITCHENETTE``), the
  simulated robot (``robot.py``: given the integer seed ``protocol.episode_seed(split, i,
  run)`` a robot client sends, and the task, ``root_state(seed, task, condition)``: with
  task ``i % 2`` trial i's state) and the sweep's frame source with a protocol split
  (``frames.py``; ``condition="training"`` draws the scene from the training distribution,
  ``protocol.training_scene``);
* ``"split"`` (``jax.random.split(root)``): the frame source with no split, whose root is
  ``fold_in(key(seed), e)`` (not a protocol trial, ``frames.seeded_state``);
* ``"streams"`` (the named streams ``"scene"`` and ``"reset"``): the training demos
  (``training.py``, a train-split root; the shipped checkpoint's data).

The episode's other keys (its policy and edit noise) come from the same root through the
benchmark's one key derivation, ``benchmark.environment.trial_key``.

``episode_state`` is pure and vmappable; every path gives bit-identical states (tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol
from byovla_jax.rng import named_key

# The training distribution as a "condition" of ``episode_state`` (not an evaluation condition).
TRAINING = "training"
SCENE_KINDS = (*protocol.CONDITIONS, TRAINING)


LAYOUTS = ("trial", "split", "streams")


def reset_keys(root: jax.Array, layout: str = "trial") -> tuple[jax.Array, jax.Array]:
    """(scene key, reset key) of an episode with root key ``root`` (the module docstring):
    ``"trial"``: both the root; ``"split"``: ``jax.random.split(root)``; ``"streams"``: its
    named streams ``"scene"`` and ``"reset"``."""
    if layout == "trial":
        return root, root
    if layout == "split":
        k_scene, k_reset = jax.random.split(root)
        return k_scene, k_reset
    if layout == "streams":
        return named_key(root, "scene"), named_key(root, "reset")
    raise ValueError(f"unknown key layout {layout!r}; known: {', '.join(LAYOUTS)}")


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
    k_scene, k_reset = reset_keys(root, "trial")
    return env.reset(k_reset, episode_scene(k_scene, task, condition))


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
