"""Collecting a suite's expert demonstrations into an RLDS dataset, shard by shard.

``collect(config, output_dir)`` writes ``{output_dir}/{suite}_expert/1.0.0/`` (features.json,
shards ``{suite}_expert-train.tfrecord-XXXXX-of-YYYYY``, dataset_info.json at the end)
and ``{output_dir}/collection.jsonl``, one line per finished shard (its task, episodes,
attempts, seconds). A shard already on disk and whole is skipped, so an interrupted
collection resumes where it stopped; one environment per task is made when its first
unfinished shard comes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

from tqdm import tqdm

from byovla_jax.data.rlds_writer import ShardedWriter
from byovla_jax.libero import demos
from byovla_jax.libero.env import LiberoEnv
from byovla_jax.libero.suites import num_tasks, task_spec


@dataclasses.dataclass(frozen=True)
class CollectConfig:
    """A demonstration collection.

    Attributes:
      suite: the suite ("libero_object").
      episodes_per_task: successful episodes per task.
      episodes_per_shard: episodes per shard (the unit of resumption).
      tasks: task ids (default: all of the suite's).
      image_size: frames' side in pixels.
      seed: the collection's seed (every scene's seed derives from it).
    """

    suite: str = "libero_object"
    episodes_per_task: int = 50
    episodes_per_shard: int = 5
    tasks: tuple[int, ...] | None = None
    image_size: int = 128
    seed: int = 0


def dataset_dir(config: CollectConfig, output_dir: str) -> str:
    """The dataset's version folder under ``output_dir``."""
    return os.path.join(output_dir, f"{config.suite}_expert", "1.0.0")


def _log(output_dir: str, record: dict) -> None:
    with open(os.path.join(output_dir, "collection.jsonl"), "a") as f:
        f.write(json.dumps(record) + "\n")


def collect(config: CollectConfig, output_dir: str, progress: bool = True) -> dict:
    """Collects (or resumes) the dataset; returns a summary (shards, episodes, attempts).

    The progress bar counts episodes kept, finished shards included.
    """
    tasks = list(config.tasks if config.tasks is not None else range(num_tasks(config.suite)))
    plans = demos.plan_shards(tasks, config.episodes_per_task, config.episodes_per_shard)
    os.makedirs(output_dir, exist_ok=True)
    writer = ShardedWriter(
        dataset_dir(config, output_dir),
        f"{config.suite}_expert",
        demos.episode_specs(config.image_size),
        num_shards=len(plans),
    )
    todo = [p for p in plans if not writer.done(p.index)]
    bar = tqdm(total=sum(p.count for p in plans), disable=not progress, unit="episode")
    bar.update(sum(p.count for p in plans) - sum(p.count for p in todo))
    env, attempts = None, 0
    for plan in todo:
        if env is None or env.task.task_id != plan.task_id:
            if env is not None:
                env.close()
            env = LiberoEnv(task_spec(config.suite, plan.task_id), image_size=config.image_size)
        start = time.time()
        episodes, tried = demos.collect_shard(env, plan, config.seed)
        writer.write(plan.index, episodes)
        attempts += tried
        bar.update(plan.count)
        record = dict(shard=plan.index, task_id=plan.task_id, episodes=plan.count)
        _log(output_dir, record | dict(attempts=tried, seconds=round(time.time() - start, 1)))
    if env is not None:
        env.close()
    bar.close()
    info = writer.finish()
    return dict(shards=len(plans), written=len(todo), attempts=attempts, info=info)
