"""Suites, tasks and the bundled initial states (needs the ``libero`` extra; no simulation)."""

from __future__ import annotations

import pytest

from byovla_jax.libero import suites
from byovla_jax.libero.scene import relevant_instances
from tests.libero.conftest import needs_libero

pytestmark = needs_libero


def test_every_listed_suite_has_ten_tasks_with_initial_states():
    for suite in suites.SUITES[:3] + suites.SUITES[5:]:
        assert suites.num_tasks(suite) == 10, suite
        n = 10 if suite.endswith("_with_milk") else 50  # LIBERO-PRO ships 10 for the milk
        assert suites.init_states(suite, 0).shape[0] == n, suite


def test_distractor_suites_are_matched_task_by_task():
    # libero_object_with_mug sorts its tasks by name; the match follows the BDDL files
    assert [
        suites.matching_task("libero_object", i, "libero_object_with_mug") for i in range(10)
    ] == [0, 4, 8, 1, 5, 9, 2, 6, 3, 7]
    for i in range(10):
        j = suites.matching_task("libero_spatial", i, "libero_spatial_with_milk")
        base, other = (
            suites.task_spec("libero_spatial", i),
            suites.task_spec("libero_spatial_with_milk", j),
        )
        assert base.instruction.split(" and ")[0].split()[-1] in other.instruction
    with pytest.raises(ValueError, match="matches tasks \\[\\]"):
        suites.matching_task("libero_object", 0, "libero_spatial")


def test_relevance_comes_from_the_goal_where_obj_of_interest_is_empty():
    from libero.libero.envs.bddl_utils import robosuite_parse_problem

    spec = suites.task_spec("libero_spatial_with_mug", 0)
    problem = robosuite_parse_problem(spec.bddl_file)
    assert problem["obj_of_interest"] == []
    assert relevant_instances(problem) == {"akita_black_bowl_1", "plate_1"}
    goal = robosuite_parse_problem(suites.task_spec("libero_goal", 3).bddl_file)
    assert relevant_instances(goal) >= {"akita_black_bowl_1", "wooden_cabinet_1"}
