"""The safety tests' shared models: one FR3 kinematics and one whole-robot collision model
per module (building either takes a while)."""

import pytest

from robot.kinematics import FR3Kinematics
from robot.safety.clearance import shared_robot
from robot.safety.robot_geometry import RobotCollision


@pytest.fixture(scope="module")
def robot() -> RobotCollision:
    return shared_robot()


@pytest.fixture(scope="module")
def kin() -> FR3Kinematics:
    return FR3Kinematics()
