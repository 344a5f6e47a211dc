"""LIBERO suites and tasks: names, horizons, BDDL files and the bundled initial states.

A task is ``(suite, task_id)``: ``libero_spatial`` task 0 is "pick up the black bowl
between the plate and the ramekin and place it on the plate". The distractor suites
(``libero_spatial_with_mug``, ``..._with_yellow_book``, ``..._with_milk``) are their base
suite's tasks with one novel object added, in the same order, so they share its horizon.

Horizons are the control steps an episode may take after the settle steps, the values
the LIBERO evaluations of OpenVLA and openpi use (``max_steps`` per suite).
"""

from __future__ import annotations

import dataclasses
import difflib

import numpy as np

from byovla_jax.libero.backend import require_libero

BASE_HORIZONS = {
    "libero_spatial": 220,
    "libero_object": 280,
    "libero_goal": 300,
    "libero_10": 520,
    "libero_90": 400,
}
DISTRACTORS = ("mug", "yellow_book", "milk")
SUITES: tuple[str, ...] = tuple(BASE_HORIZONS) + tuple(
    f"{base}_with_{d}"
    for base in ("libero_spatial", "libero_object", "libero_goal")
    for d in DISTRACTORS
    if not (base == "libero_object" and d == "milk")  # the object suite has a milk already
)


def base_suite(suite: str) -> str:
    """The plain suite a distractor suite extends (libero_spatial_with_mug: libero_spatial)."""
    return suite.split("_with_")[0]


def horizon(suite: str) -> int:
    """The suite's standard episode length in control steps (after the settle steps)."""
    check_suite(suite)
    return BASE_HORIZONS[base_suite(suite)]


def check_suite(suite: str) -> None:
    """Raises ValueError naming the closest known suites when ``suite`` is not one of them."""
    if suite not in SUITES:
        close = difflib.get_close_matches(suite, SUITES, n=3)
        hint = f"; did you mean {close}?" if close else f" (known: {', '.join(SUITES)})"
        raise ValueError(f"unknown LIBERO suite {suite!r}{hint}")


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """One LIBERO task.

    Attributes:
      suite: the suite's name ("libero_object").
      task_id: its index in the suite (0-9 for the 10-task suites).
      name: the task's file stem ("pick_up_the_alphabet_soup_and_place_it_in_the_basket").
      instruction: the language instruction, lower case as LIBERO's evaluations give it.
      bddl_file: path of the task's BDDL problem file.
      horizon: control steps per episode (``horizon(suite)``).
    """

    suite: str
    task_id: int
    name: str
    instruction: str
    bddl_file: str
    horizon: int


def _benchmark(suite: str):
    check_suite(suite)
    benchmark, _ = require_libero()
    return benchmark.get_benchmark_dict()[suite]()


def num_tasks(suite: str) -> int:
    """Tasks in the suite (10 for spatial, object, goal and their distractor suites)."""
    return _benchmark(suite).n_tasks


def task_spec(suite: str, task_id: int) -> TaskSpec:
    """The task ``task_id`` of ``suite``.

    Raises:
      ValueError: unknown suite, or ``task_id`` out of range.
    """
    bench = _benchmark(suite)
    if not 0 <= task_id < bench.n_tasks:
        raise ValueError(f"{suite} has tasks 0..{bench.n_tasks - 1}, got task_id={task_id}")
    task = bench.get_task(task_id)
    return TaskSpec(
        suite=suite,
        task_id=task_id,
        name=task.name,
        instruction=task.language,
        bddl_file=bench.get_task_bddl_file_path(task_id),
        horizon=horizon(suite),
    )


def init_states(suite: str, task_id: int) -> np.ndarray:
    """The task's bundled initial states, float64[N, D] flattened MuJoCo states (N = 50).

    They are LIBERO's evaluation scenes: demonstrations come from the placement sampler.
    """
    states = _benchmark(suite).get_task_init_states(task_id)
    return np.asarray(states, np.float64)


def _predicates(suite: str, task_id: int) -> tuple[set, set]:
    """The task's BDDL goal and initial predicates, as sets of tuples."""
    require_libero()
    from libero.libero.envs.bddl_utils import robosuite_parse_problem

    problem = robosuite_parse_problem(task_spec(suite, task_id).bddl_file)
    goal = {tuple(p) for p in problem["goal_state"]}
    return goal, {tuple(p) for p in problem["initial_state"]}


def matching_task(suite: str, task_id: int, other: str) -> int:
    """The task of suite ``other`` that is task ``task_id`` of ``suite`` with objects added.

    Distractor suites do not keep their base suite's order (libero_object_with_mug sorts
    its tasks by name), so a trial's task is matched by its BDDL file: the same goal, and
    every initial placement of the base task among the other's.

    Raises:
      ValueError: no task, or several, match.
    """
    goal, init = _predicates(suite, task_id)
    found = []
    for j in range(num_tasks(other)):
        other_goal, other_init = _predicates(other, j)
        if other_goal == goal and init <= other_init:
            found.append(j)
    if len(found) != 1:
        raise ValueError(f"{suite} task {task_id} matches tasks {found} of {other}, not one")
    return found[0]
