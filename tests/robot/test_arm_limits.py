"""FrankyArm plans with the FR3's limits, not franky's Panda defaults, against a real
franky-sim server: the limits set on connect, a wrist motion that the Panda's joint
velocities slowed is faster and still reaches its target without a reflex."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import numpy as np
import pytest

from robot.arm.dynamics import LIMIT_MARGIN, fr3_limits
from robot.arm.franky import FrankyArm
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.safety import limits
from tests.fixtures.franky_server import franky_sim_server

log = logging.getLogger(__name__)

HOST = "127.0.0.71"
PANDA_JOINT_VELOCITY = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])  # franky's
WRIST = np.array([0.0, 0.0, 0.0, 0.0, 1.6, 1.2, 2.4])  # rad: joints 5-7, the FR3's fastest


@pytest.fixture(scope="module")
def arm() -> Iterator[FrankyArm]:
    with franky_sim_server(HOST), FrankyArm(HOST, kinematics=FR3Kinematics()) as arm:
        yield arm


def _timed(arm: FrankyArm, q: np.ndarray) -> float:
    """Robot seconds of a full-factor joint motion to ``q`` from rest, to franky's end."""
    arm.move_joints(q - WRIST / 2, dynamics_factor=1.0)
    assert arm.wait_settled(tolerance_rad=1e-3)
    t0 = arm.state().time_s
    arm.move_joints(q + WRIST / 2, dynamics_factor=1.0)
    took = arm.state().time_s - t0
    assert arm.wait_settled(tolerance_rad=1e-3)
    assert np.max(np.abs(arm.state().q - (q + WRIST / 2))) < 1e-3  # reached, no reflex
    return took


def test_the_fr3s_limits_are_set_on_connect(arm):
    for name, value in fr3_limits().items():
        np.testing.assert_allclose(getattr(arm.robot, name).get(), value)
    np.testing.assert_allclose(arm.robot.joint_velocity_limit.get(), LIMIT_MARGIN * limits.DQ_MAX)
    assert arm.robot.translation_acceleration_limit.get() <= limits.CARTESIAN_MAX_ACCELERATION


def test_a_wrist_motion_is_faster_with_the_fr3s_limits_and_reaches_its_target(arm):
    q = Q_HOME.copy()
    fr3 = _timed(arm, q)
    arm.robot.joint_velocity_limit.set(PANDA_JOINT_VELOCITY)
    try:
        panda = _timed(arm, q)
    finally:
        arm.robot.joint_velocity_limit.set(fr3_limits()["joint_velocity_limit"])
    log.info("wrist motion: %.3f s with the FR3's limits, %.3f s with the Panda's", fr3, panda)
    assert fr3 < 0.85 * panda
