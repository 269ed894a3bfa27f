"""The rig's contact log, against the real rig process: the arm driven through franky (limits
and workspace checked by FrankyArm) into a branch, and through free space."""

import contextlib

import numpy as np
import pytest

from localisation import geometry as g
from robot.arm.base import ArmError
from robot.arm.franky import FrankyArm
from robot.gripper.franky import FrankyGripper
from robot.kinematics import Q_HOME
from robot.sim.client import Mocap
from robot.sim.world import generate_world, segment_distance

# TCP axis along +x (towards the tree), fingers closing along the base y axis.
R_APPROACH = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
BACK = np.array([0.25, 0.0, 0.0])  # the start of the push into the branch, m before it


@pytest.fixture(scope="module")
def arm(rig):
    with FrankyArm(rig.robot_host) as a:
        yield a
        with contextlib.suppress(ArmError):
            a.recover()
        a.move_joints(Q_HOME)  # out of the fixed camera's view, as the session found it
        assert a.wait_settled(timeout=8.0)


@pytest.fixture(scope="module")
def gripper(rig):
    with FrankyGripper(rig.robot_host) as gr:
        yield gr


def _open_branch(world) -> tuple[int, np.ndarray]:
    """A fruit's branch and its midpoint, where the straight way in along +x passes farthest
    from every fruit (the test knows the world; perception does not)."""

    def room(i: int) -> float:
        b = world.branches[i]
        p = (b.start + b.end) / 2
        return min(segment_distance(f.centre, p - BACK, p) - f.radius for f in world.fruits)

    stems = [i for i, b in enumerate(world.branches) if b.fruit is not None]
    i = max(stems, key=room)
    b = world.branches[i]
    return i, (b.start + b.end) / 2


def test_a_motion_through_free_space_logs_no_contact(rig, arm):
    mocap = Mocap(rig.channel)
    arm.move_to_pose(g.make_transform(R_APPROACH, [0.30, -0.10, 0.55]))
    assert arm.wait_settled(timeout=8.0)
    mocap.contact_log(reset=True)
    arm.move_linear(g.make_transform(R_APPROACH, [0.40, -0.10, 0.50]))  # as test_rig_arm
    assert arm.wait_settled(timeout=8.0)
    log = mocap.contact_log(reset=True)
    assert log["steps"] > 300, "the log ran through the motion"
    assert log["contacts"] == []


def test_a_motion_into_a_branch_is_logged_as_the_hand_or_a_link_on_it(rig, arm, gripper):
    mocap = Mocap(rig.channel)
    i, p = _open_branch(generate_world(rig.scenario))
    gripper.move(0.0)  # fingers together: they meet the branch rather than straddle it
    arm.move_to_pose(g.make_transform(R_APPROACH, p - BACK))
    assert arm.wait_settled(timeout=8.0)
    before = mocap.contact_log(reset=True)
    assert before["since"] < before["until"]
    try:
        arm.move_linear(g.make_transform(R_APPROACH, p - [0.02, 0.0, 0.0]))
        arm.wait_settled(timeout=4.0)  # blocked by the branch: it may not settle
    except ArmError:
        pass  # a reflex on the blocked arm: the contact is what is tested
    log = mocap.contact_log(reset=True)
    with contextlib.suppress(ArmError):
        arm.recover()
        arm.move_linear(g.make_transform(R_APPROACH, p - BACK))
        arm.wait_settled(timeout=8.0)
    gripper.open()
    rig.channel.reset_fruit()  # leave the tree as the session found it
    on_branch = [c for c in log["contacts"] if c["touched_geom"] == f"branch{i}"]
    assert on_branch, log["contacts"]
    assert {c["toucher"] for c in on_branch} <= {"hand", "link"}
    assert all(c["touched"] == "branch" for c in on_branch)
    hit = max(on_branch, key=lambda c: c["max_normal_force_n"])
    assert hit["max_normal_force_n"] > 0.5 and hit["steps"] >= 1
    assert log["since"] <= hit["first_s"] <= hit["last_s"] <= log["until"]
