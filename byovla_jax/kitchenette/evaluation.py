"""The kitchenette benchmark: the benchmark's evaluation (``benchmark/evaluation.py``) run on
the kitchenette (``environment.KITCHENETTE``), with its removal analysis.

    run(config, output_dir) -> list of {method, condition, successes, trials, rate, ci_low,
                                        ci_high, fallback_episodes}

Settings: ``experiments/configs/kitchenette_eval.py``; the script
``experiments/kitchenette_eval.py``. The conditions, splits, seeds and declared variants are
the kitchenette's protocol's (``protocol.py``); the methods, the closed loop, the tests and
the report are the benchmark's.
"""

from __future__ import annotations

import functools
import pathlib

from byovla_jax.benchmark import evaluation as benchmark
from byovla_jax.benchmark import removal as benchmark_removal
from byovla_jax.benchmark.evaluation import episode_localizer, replot, trial_indices
from byovla_jax.benchmark.methods import METHOD_LABELS
from byovla_jax.kitchenette import protocol
from byovla_jax.kitchenette.environment import KITCHENETTE
from byovla_jax.stats import wilson_interval

__all__ = [
    "CONDITIONS",
    "METHOD_LABELS",
    "available_methods",
    "episode_localizer",
    "removal_rows",
    "replot",
    "run",
    "run_cell",
    "trial_indices",
    "validate",
    "wilson_interval",
]

CONDITIONS = protocol.CONDITIONS
SPLITS = KITCHENETTE.splits

# The main job's results, and where a smoke run goes instead (never over the main results).
MAIN_OUTPUT_DIR = "outputs/kitchenette"
SMOKE_OUTPUT_DIR = "outputs/kitchenette_smoke"


def available_methods() -> tuple[str, ...]:
    """The benchmark's methods the kitchenette's protocol declares (selectors registered)."""
    return tuple(m for m in benchmark.available_methods() if m in KITCHENETTE.methods)


def choose_output_dir(output_dir: str | None, smoke: bool) -> pathlib.Path:
    """The folder a run writes to: ``output_dir`` if given, else the main or smoke folder.

    Raises:
      ValueError: a smoke run was pointed at the main results folder.
    """
    return benchmark.choose_output_dir(output_dir, smoke, MAIN_OUTPUT_DIR, SMOKE_OUTPUT_DIR)


def validate(config) -> tuple[list[str], list[str]]:
    """The run's (methods, conditions); ValueError naming the first bad setting."""
    return benchmark.validate(config, KITCHENETTE)


def run_cell(policy, method: str, condition: str, config, progress=None, example=None):
    """``benchmark.evaluation.run_cell`` on the kitchenette: (successes, trials, episodes)."""
    return benchmark.run_cell(policy, method, condition, config, KITCHENETTE, progress, example)


removal_rows = functools.partial(benchmark_removal.removal_rows, simulator=KITCHENETTE)


def run(config, output_dir) -> list[dict]:
    """Evaluates every method x condition of ``config`` in the kitchenette, then the removal
    analysis; writes tables, JSON and figures to ``output_dir`` (``benchmark.evaluation``)."""
    return benchmark.run(config, output_dir, KITCHENETTE, removal_rows)
