r"""Time the LIBERO environment on this machine: make, reset, step, render, regions, oracle.

    python experiments/libero_timing.py --output_dir=outputs/libero_timing
    python experiments/libero_timing.py --repeats=5 --processes=0     # a quick look

Writes ``timing.json``: seconds per call (median), and the throughput of policy calls
(a render and ``--chunk`` control steps per episode) for B episodes in one process
(``LiberoBatch``) and, with ``--processes=2``, for two processes with one episode each.
Numbers depend on the load: the load average is recorded beside them.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import statistics
import time

import numpy as np
from absl import app, flags

from byovla_jax.libero.env import LiberoEnv
from byovla_jax.libero.suites import task_spec
from byovla_jax.libero.vector import LiberoBatch, Trial
from byovla_jax.runs import cli

_SUITE = flags.DEFINE_string("suite", "libero_object", "the LIBERO suite")
_TASK = flags.DEFINE_integer("task", 0, "the task")
_REPEATS = flags.DEFINE_integer("repeats", 20, "timed calls per measurement")
_CHUNK = flags.DEFINE_integer("chunk", 4, "control steps per policy call")
_SIZES = flags.DEFINE_list("sizes", ["1", "2"], "episodes per batch (one process)")
_PROCESSES = flags.DEFINE_integer("processes", 2, "processes for the multi-process run (0: none)")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/libero_timing", "output folder")


def _median(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _calls(env: LiberoEnv, repeats: int) -> dict:
    env.reset(init_state=0)
    still = np.array([0, 0, 0, 0, 0, 0, -1.0])
    out = dict(
        reset_init_state=_median(lambda: env.reset(init_state=0), 3),
        reset_sampled=_median(lambda: env.reset(seed=1), 3),
        step=_median(lambda: env.step(still), repeats),
        render=_median(env.render, repeats),
        regions=_median(env.regions, repeats),
        render_without=_median(lambda: env.render_without(["milk_1"]), repeats),
    )
    return {k: round(v, 4) for k, v in out.items()}


def _policy_calls(batch: LiberoBatch, calls: int, chunk: int) -> float:
    """Seconds per policy call of the whole batch: render B frames, then ``chunk`` steps."""
    still = np.tile([0, 0, 0, 0, 0, 0, -1.0], (batch.size, 1))
    start = time.perf_counter()
    for _ in range(calls):
        batch.render()
        for _ in range(chunk):
            batch.step(still)
    return (time.perf_counter() - start) / calls


def _worker(args) -> float:
    suite, task, calls, chunk = args
    batch = LiberoBatch()
    batch.reset([Trial(suite, task, init_state=0)])
    seconds = _policy_calls(batch, calls, chunk)
    batch.close()
    return seconds


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    suite, task, repeats, chunk = _SUITE.value, _TASK.value, _REPEATS.value, _CHUNK.value
    out = dict(suite=suite, task=task, load_before=os.getloadavg(), chunk=chunk)
    start = time.perf_counter()
    env = LiberoEnv(task_spec(suite, task))
    out["make"] = round(time.perf_counter() - start, 1)
    out["per_call"] = _calls(env, repeats)
    env.close()
    out["batch"] = {}
    batch = LiberoBatch()
    for size in (int(s) for s in _SIZES.value):
        batch.reset([Trial(suite, task, init_state=i) for i in range(size)])
        sec = _policy_calls(batch, repeats, chunk)
        out["batch"][size] = dict(seconds_per_call=round(sec, 4), episodes_per_s=size / sec)
    batch.close()
    if _PROCESSES.value:
        n = _PROCESSES.value
        with multiprocessing.get_context("spawn").Pool(n) as pool:
            secs = pool.map(_worker, [(suite, task, repeats, chunk)] * n)
        out["processes"] = dict(n=n, seconds_per_call=secs, episodes_per_s=sum(1 / s for s in secs))
    out["load_after"] = os.getloadavg()
    os.makedirs(_OUTPUT_DIR.value, exist_ok=True)
    with open(os.path.join(_OUTPUT_DIR.value, "timing.json"), "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    cli.run(main)
