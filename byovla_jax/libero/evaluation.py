"""The LIBERO benchmark: the benchmark's evaluation (``benchmark/evaluation.py``) run on
LIBERO (``simulator.LIBERO``), with its removal analysis.

    run(config, output_dir) -> list of {method, condition, successes, trials, rate, ci_low,
                                        ci_high, fallback_episodes}

Settings: ``byovla_jax/libero/eval_config.py``; the script ``experiments/libero_eval.py``.
The conditions, splits, thresholds and declared variants are LIBERO's protocol's
(``protocol.py``); the methods, the closed loop, the tests and the report are the
benchmark's.
"""

from __future__ import annotations

import functools
import pathlib

from byovla_jax.benchmark import evaluation as benchmark
from byovla_jax.benchmark import removal as benchmark_removal
from byovla_jax.libero import protocol
from byovla_jax.libero.simulator import LIBERO

CONDITIONS = protocol.CONDITIONS

# The protocol's table, and where a smoke run goes instead (never over the main results).
MAIN_OUTPUT_DIR = "outputs/libero"
SMOKE_OUTPUT_DIR = "outputs/libero_smoke"


def available_methods() -> tuple[str, ...]:
    """The benchmark's methods LIBERO's protocol declares (selectors registered)."""
    return tuple(m for m in benchmark.available_methods() if m in LIBERO.methods)


def choose_output_dir(output_dir: str | None, smoke: bool) -> pathlib.Path:
    """The folder a run writes to: ``output_dir`` if given, else the main or smoke folder.

    Raises:
      ValueError: a smoke run was pointed at the main results folder.
    """
    return benchmark.choose_output_dir(output_dir, smoke, MAIN_OUTPUT_DIR, SMOKE_OUTPUT_DIR)


def validate(config) -> tuple[list[str], list[str]]:
    """The run's (methods, conditions); ValueError naming the first bad setting (a trial
    past the split's end among them)."""
    methods, conditions = benchmark.validate(config, LIBERO)
    n = protocol.split_trials(config.split)
    past = [i for i in benchmark.trial_indices(config) if i >= n]
    if past:
        raise ValueError(f"the {config.split} split has trials 0..{n - 1}; got {past[:5]}")
    return methods, conditions


def run_cell(policy, method: str, condition: str, config, progress=None, example=None):
    """``benchmark.evaluation.run_cell`` on LIBERO: (successes, trials, episodes)."""
    return benchmark.run_cell(policy, method, condition, config, LIBERO, progress, example)


removal_rows = functools.partial(benchmark_removal.removal_rows, simulator=LIBERO)


def run(config, output_dir) -> list[dict]:
    """Evaluates every method x condition of ``config`` on LIBERO, then the removal
    analysis; writes tables, JSON and figures to ``output_dir`` (``benchmark.evaluation``).
    The MuJoCo environments it made are closed at the end."""
    try:
        return benchmark.run(config, output_dir, LIBERO, removal_rows)
    finally:
        LIBERO.close()
