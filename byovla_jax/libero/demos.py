"""Expert demonstrations on LIBERO scenes, as RLDS episodes in resumable shards.

    plan_shards(suite, tasks, episodes_per_task, per_shard)  -> ShardPlan per shard
    collect_shard(env, plan, seed)   the expert on scenes from LIBERO's placement sampler
                                     (never the bundled initial states, which are for
                                     evaluation), keeping successful episodes, until the
                                     shard has its count; every scene's seed derives from
                                     (seed, task, shard, attempt), so a shard is the same
                                     whenever and wherever it is collected
    episode_specs(image_size)        the RLDS features (``data.rlds_writer.ShardedWriter``)

Each step holds the frame the policy would see before acting (the agentview camera,
upright, PNG so a training frame equals an evaluation frame bit for bit), the 8-D
proprioception, the expert's action and the instruction.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from byovla_jax.data.features import FeatureSpec
from byovla_jax.libero.expert import ExpertConfig, PickPlaceExpert


@dataclasses.dataclass(frozen=True)
class ShardPlan:
    """What one shard holds: ``count`` successful episodes of one task.

    Attributes:
      index: the shard's index in the dataset.
      task_id: the task.
      shard_in_task: the shard's index among its task's shards.
      count: episodes it holds.
    """

    index: int
    task_id: int
    shard_in_task: int
    count: int


def plan_shards(tasks: list[int], episodes_per_task: int, per_shard: int) -> list[ShardPlan]:
    """Shards task by task, ``per_shard`` episodes each (a task's last one may hold fewer)."""
    if episodes_per_task < 1 or per_shard < 1:
        raise ValueError("episodes_per_task and per_shard must be positive")
    plans = []
    for task in tasks:
        for j, start in enumerate(range(0, episodes_per_task, per_shard)):
            count = min(per_shard, episodes_per_task - start)
            plans.append(ShardPlan(len(plans), task, j, count))
    return plans


def scene_seed(seed: int, task_id: int, shard_in_task: int, attempt: int) -> int:
    """The placement sampler's seed for one attempt (a uint32 from NumPy's SeedSequence)."""
    entropy = [seed, task_id, shard_in_task, attempt]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def episode_specs(image_size: int) -> list[FeatureSpec]:
    """The RLDS features of a LIBERO demonstration."""
    img = (image_size, image_size, 3)

    def _step(key, kind, dtype, shape, encoding="none"):
        return FeatureSpec(f"steps/{key}", kind, dtype, shape, encoding, True)

    def _meta(key, kind, dtype):
        return FeatureSpec(f"episode_metadata/{key}", kind, dtype, (), "none", False)

    return [
        _step("observation/image", "image", "uint8", img, "png"),
        _step("observation/state", "tensor", "float32", (8,)),
        _step("action", "tensor", "float32", (7,)),
        _step("reward", "tensor", "float32", ()),
        _step("discount", "tensor", "float32", ()),
        _step("is_first", "tensor", "bool", ()),
        _step("is_last", "tensor", "bool", ()),
        _step("is_terminal", "tensor", "bool", ()),
        _step("language_instruction", "text", "str", (), "utf-8"),
        _meta("suite", "text", "str"),
        _meta("task_id", "tensor", "int64"),
        _meta("seed", "tensor", "int64"),
        _meta("file_path", "text", "str"),
    ]


def record_episode(env, seed: int, config: ExpertConfig | None = None) -> dict:
    """The expert's episode on the scene ``seed`` samples, as an RLDS episode dict.

    Returns:
      ``{flat key: values}`` for ``episode_specs``, plus ``"success"`` (LIBERO's check
      at the end) that the writer does not store.
    """
    env.reset(seed=seed)
    expert = PickPlaceExpert(env, config)
    frames, states, actions = [], [], []
    while not env.done:
        frames.append(env.render())  # [H, W, 3], what a policy sees before acting
        states.append(env.proprio())
        actions.append(expert.act())
        env.step(actions[-1])
    t = len(actions)
    last = np.arange(t) == t - 1
    task = env.task
    return {
        "steps/observation/image": np.stack(frames),
        "steps/observation/state": np.stack(states),
        "steps/action": np.stack(actions).astype(np.float32),
        "steps/reward": (last & env.success).astype(np.float32),
        "steps/discount": np.ones(t, np.float32),
        "steps/is_first": np.arange(t) == 0,
        "steps/is_last": last,
        "steps/is_terminal": last & env.success,
        "steps/language_instruction": [task.instruction] * t,
        "episode_metadata/suite": task.suite,
        "episode_metadata/task_id": task.task_id,
        "episode_metadata/seed": seed,
        "episode_metadata/file_path": f"{task.suite}/task_{task.task_id}/seed_{seed}",
        "success": bool(env.success),
    }


def collect_shard(
    env,
    plan: ShardPlan,
    seed: int,
    *,
    max_attempts: int | None = None,
    on_episode: Callable[[dict], None] | None = None,
) -> tuple[list[dict], int]:
    """Successful expert episodes for one shard, and the attempts they took.

    Args:
      env: a ``LiberoEnv`` of the plan's task.
      plan: the shard.
      seed: the collection's seed.
      max_attempts: give up after this many scenes (default ``3 * plan.count``).
      on_episode: called with each attempt's episode (for progress and logs).

    Raises:
      RuntimeError: the expert failed too often to fill the shard.
    """
    if env.task.task_id != plan.task_id:
        raise ValueError(f"shard {plan.index} is task {plan.task_id}; env is {env.task.task_id}")
    limit = max_attempts or 3 * plan.count
    kept, attempt = [], 0
    while len(kept) < plan.count:
        if attempt >= limit:
            raise RuntimeError(
                f"shard {plan.index} (task {plan.task_id}): {len(kept)} successes in {attempt}"
                " attempts; the expert fails this task too often"
            )
        episode = record_episode(env, scene_seed(seed, plan.task_id, plan.shard_in_task, attempt))
        attempt += 1
        if on_episode is not None:
            on_episode(episode)
        if episode.pop("success"):
            kept.append(episode)
    return kept, attempt
