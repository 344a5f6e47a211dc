r"""The scripted expert's success on LIBERO training scenes (the placement sampler's).

    python experiments/libero_expert.py --suite=libero_object --scenes=20 \
        --output_dir=outputs/libero_expert                   # every task, 20 scenes each
    python experiments/libero_expert.py --tasks=0,1 --scenes=3   # a quick look

Scenes are drawn with seeds from ``(--seed, task, 0, attempt)`` (``demos.scene_seed``);
the default ``--seed=1`` keeps them apart from a collection made with ``--seed=0``.
Writes ``expert.json`` (per task: successes, scenes, steps) and prints the table.
"""

from __future__ import annotations

import json
import os
import time

from absl import app, flags

from byovla_jax.libero.demos import scene_seed
from byovla_jax.libero.env import LiberoEnv
from byovla_jax.libero.expert import run_expert
from byovla_jax.libero.suites import num_tasks, task_spec
from byovla_jax.runs import cli

_SUITE = flags.DEFINE_string("suite", "libero_object", "the LIBERO suite")
_TASKS = flags.DEFINE_list("tasks", None, "task ids (default: all)")
_SCENES = flags.DEFINE_integer("scenes", 20, "sampled scenes per task")
_SEED = flags.DEFINE_integer("seed", 1, "the scenes' seed")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/libero_expert", "output folder")


def _task_row(suite: str, task_id: int, scenes: int, seed: int) -> dict:
    start = time.time()
    env = LiberoEnv(task_spec(suite, task_id))
    made = time.time() - start
    runs = [run_expert(env, scene_seed(seed, task_id, 0, i)) for i in range(scenes)]
    env.close()
    return dict(
        task_id=task_id,
        instruction=env.task.instruction,
        successes=sum(ok for ok, _ in runs),
        scenes=scenes,
        mean_steps=round(sum(t for _, t in runs) / scenes, 1),
        seconds_per_episode=round((time.time() - start - made) / scenes, 2),
        seconds_to_make=round(made, 1),
    )


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    suite = _SUITE.value
    tasks = range(num_tasks(suite)) if _TASKS.value is None else [int(t) for t in _TASKS.value]
    os.makedirs(_OUTPUT_DIR.value, exist_ok=True)
    rows = []
    for task_id in tasks:
        rows.append(_task_row(suite, task_id, _SCENES.value, _SEED.value))
        r = rows[-1]
        print(f"task {task_id}: {r['successes']}/{r['scenes']}  {r['instruction']}", flush=True)
        with open(os.path.join(_OUTPUT_DIR.value, "expert.json"), "w") as f:
            json.dump(dict(suite=suite, seed=_SEED.value, tasks=rows), f, indent=1)
    total = sum(r["successes"] for r in rows), sum(r["scenes"] for r in rows)
    print(f"all: {total[0]}/{total[1]} = {total[0] / total[1]:.1%}")


if __name__ == "__main__":
    cli.run(main)
