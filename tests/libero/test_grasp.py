"""The expert's grasp geometry: hand-checkable clearances, and a plan on a tiny MuJoCo scene."""

from __future__ import annotations

import numpy as np
import pytest

from byovla_jax.libero import grasp
from tests.libero.conftest import needs_libero


def test_clearance_of_the_hand_footprint_by_hand():
    along_y = np.array([0.0, 1.0])  # fingers along y: the footprint is 7 cm (x) by 21 cm (y)
    box = (np.array([0.05, -0.01, 0.0]), np.array([0.10, 0.01, 0.1]))
    assert grasp._clearance(np.zeros(2), along_y, [box]) == pytest.approx(0.05 - 0.035)
    along_x = np.array([1.0, 0.0])  # turned: the footprint reaches x = 0.105, into the box
    assert grasp._clearance(np.zeros(2), along_x, [box]) == 0.0
    assert grasp._clearance(np.zeros(2), along_x, []) == np.inf
    assert grasp._wrap(np.pi) == pytest.approx(0.0) and grasp._wrap(np.pi / 2) == -np.pi / 2
    np.testing.assert_allclose(grasp.yaw_matrix(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


_SCENE = """
<mujoco><worldbody>
  <body name="cheese" pos="0 0 0.01"><geom type="box" size="0.04 0.02 0.01"/></body>
  <body name="can" pos="0.05 -0.09 0.06"><geom type="cylinder" size="0.03 0.06"/></body>
</worldbody></mujoco>
"""


@needs_libero
def test_a_box_is_grasped_across_its_short_side_away_from_a_tall_neighbour():
    import mujoco

    model = mujoco.MjModel.from_xml_string(_SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cheese, can = np.array([0]), np.array([1])
    lo, hi = grasp.geom_box(model, data, cheese)
    np.testing.assert_allclose(lo, [-0.04, -0.02, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi, [0.04, 0.02, 0.02], atol=1e-9)
    axis, half = grasp.long_axis(model, data, cheese)
    assert abs(axis[0]) == pytest.approx(1.0) and half == pytest.approx(0.04)
    fingers = np.array([0.0, 1.0])  # already across the box's short side (y)
    turn, offset = grasp.plan_grasp(model, data, cheese, [], fingers, grasp_z=0.01)
    assert turn == pytest.approx(0.0, abs=1e-9) and np.allclose(offset, 0.0)
    turn, offset = grasp.plan_grasp(model, data, cheese, [can], fingers, grasp_z=0.01)
    assert turn == pytest.approx(0.0, abs=1e-9)
    assert offset[0] < -0.01 and offset[1] == 0.0  # slides along the box, away from the can
    turned = np.array([1.0, 0.0])  # fingers along the long side: turn a quarter
    turn, _ = grasp.plan_grasp(model, data, cheese, [], turned, grasp_z=0.01)
    assert abs(turn) == pytest.approx(np.pi / 2)


_BOWL = """
<mujoco><worldbody>
  <body name="bowl" pos="0 0 0.025"><geom type="cylinder" size="0.053 0.025"/></body>
  <body name="cup" pos="0.09 0 0.05"><geom type="cylinder" size="0.02 0.05"/></body>
</worldbody></mujoco>
"""


@needs_libero
def test_a_bowl_is_held_by_its_rim_on_the_side_away_from_a_neighbour():
    import mujoco

    model = mujoco.MjModel.from_xml_string(_BOWL)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bowl, cup = np.array([0]), np.array([1])
    assert grasp.is_rim_grasp(model, data, bowl) and not grasp.is_rim_grasp(model, data, cup)
    fingers = np.array([0.0, 1.0])
    turn, offset = grasp.plan_grasp(model, data, bowl, [cup], fingers, grasp_z=0.03)
    radius = 0.053 - grasp.RIM_INSET
    assert np.linalg.norm(offset) == pytest.approx(radius)
    assert offset[0] < 1e-9  # the cup stands at +x: not the rim point that faces it
    assert turn == pytest.approx(0.0)  # the +y point is clear without turning the hand
    along = grasp.yaw_matrix(turn)[:2, :2] @ fingers
    assert abs(along @ offset / radius) == pytest.approx(1.0)  # fingers along the radius
