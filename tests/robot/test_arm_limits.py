"""FrankyArm plans with the FR3's limits where franky allows them, against a real franky-sim
server: franky's Cartesian acceleration and jerk (the Panda's 13 m/s², 6500 m/s³) brought
down to the FR3's, the joint velocities left at franky's most (below the FR3's), and a
straight motion at the full factor still reaching its goal."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from robot.arm.dynamics import FRANKY_JOINT_VELOCITY_MAX, LIMIT_MARGIN
from robot.arm.franky import FrankyArm
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.safety import limits
from tests.fixtures.franky_server import franky_sim_server

HOST = "127.0.0.71"


@pytest.fixture(scope="module")
def arm() -> Iterator[FrankyArm]:
    with franky_sim_server(HOST), FrankyArm(HOST, kinematics=FR3Kinematics()) as arm:
        yield arm


def test_the_fr3s_limits_are_set_on_connect_where_franky_allows_them(arm):
    r, m = arm.robot, LIMIT_MARGIN
    assert np.isclose(r.translation_acceleration_limit.get(), m * limits.CARTESIAN_MAX_ACCELERATION)
    assert np.isclose(r.translation_jerk_limit.get(), m * limits.CARTESIAN_MAX_JERK)
    assert r.translation_acceleration_limit.get() < r.translation_acceleration_limit.max
    np.testing.assert_allclose(r.joint_velocity_limit.get(), FRANKY_JOINT_VELOCITY_MAX)
    assert np.all(r.joint_velocity_limit.get() <= limits.DQ_MAX)
    assert r.translation_velocity_limit.get() <= limits.CARTESIAN_MAX_VELOCITY


def test_a_straight_motion_at_the_full_factor_reaches_its_goal(arm):
    arm.move_joints(Q_HOME)
    assert arm.wait_settled()
    T = arm.state().T_base_tcp.copy()
    T[:3, 3] += [0.0, 0.15, -0.05]
    arm.move_linear(T, dynamics_factor=1.0)
    assert arm.wait_settled(tolerance_rad=1e-3)
    assert np.linalg.norm(arm.state().T_base_tcp[:3, 3] - T[:3, 3]) < 1e-3
