"""The arm and hand driven through franky against the real rig process."""

import numpy as np
import pytest

from localisation import geometry as g
from robot.arm.franky import FrankyArm
from robot.gripper.franky import FrankyGripper
from robot.kinematics import FR3Kinematics
from robot.sim.client import Mocap

# TCP axis along +x (towards the tree), fingers closing along the base y axis.
R_APPROACH = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def arm(rig):
    with FrankyArm(rig.robot_host) as a:
        yield a


@pytest.fixture(scope="module")
def gripper(rig):
    with FrankyGripper(rig.robot_host) as gr:
        yield gr


def test_tcp_reaches_a_commanded_pose_within_1_mm(arm):
    kin = FR3Kinematics()
    target = g.make_transform(R_APPROACH, [0.30, -0.10, 0.55])
    arm.move_to_pose(target)
    assert arm.wait_settled(timeout=5.0)
    T = kin.fk(arm.state().q)
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 0.001
    assert np.degrees(g.rotation_error(T, target)) < 0.1
    # and a straight-line move of 10 cm
    target2 = target.copy()
    target2[:3, 3] += [0.10, 0.0, -0.05]
    arm.move_linear(target2)
    assert arm.wait_settled(timeout=5.0)
    assert np.linalg.norm(kin.fk(arm.state().q)[:3, 3] - target2[:3, 3]) < 0.001


def _free_fruit(fruits):
    """The fruit with the most room around it in the y–z plane (the hand is wide along y)."""

    def room(f):
        c = np.array(f["centre"])
        others = [np.linalg.norm((np.array(o["centre"]) - c)[1:]) for o in fruits if o is not f]
        return min(others, default=1.0)

    return max(fruits, key=room)


def test_grasp_pull_off_and_lift_a_fruit(rig, arm, gripper):
    mocap = Mocap(rig.channel)  # the test knows the truth; perception does not
    fruit = _free_fruit([f for f in mocap.fruits() if f["attached"]])
    c = np.array(fruit["centre"])
    gripper.open()
    arm.move_to_pose(g.make_transform(R_APPROACH, c - [0.15, 0.0, 0.0]))
    arm.wait_settled()
    arm.move_linear(g.make_transform(R_APPROACH, c))
    arm.wait_settled()
    grasp = gripper.grasp(force=40.0)
    assert grasp.grasped, grasp
    assert abs(grasp.width_m - 2 * fruit["radius"]) < 0.01
    arm.move_linear(g.make_transform(R_APPROACH, c - [0.12, 0.0, -0.02]))  # pull back and down
    arm.wait_settled()
    arm.move_linear(g.make_transform(R_APPROACH, c - [0.12, 0.0, -0.15]))  # lift
    arm.wait_settled()
    after = next(f for f in mocap.fruits() if f["id"] == fruit["id"])
    assert not after["attached"], "the stem should have broken"
    assert after["held"], "the fruit should be between the fingers"
    assert after["centre"][2] > c[2] + 0.1
    broken = [e for e in rig.channel.status()["events"] if e["event"] == "stem_broken"]
    assert any(e["fruit"] == fruit["id"] for e in broken)
    gripper.open()
