"""``move_joint_path`` on the arm and the guarded arm, against the in-memory franky stand-in:
what is commanded, what is refused before anything moves, and the stop latch."""

from __future__ import annotations

import numpy as np
import pytest

from robot.arm.base import Arm, MotionRefused, MotionStopped
from robot.kinematics import Q_HOME
from robot.safety.guarded import GuardedArm
from robot.safety.keepout import Cylinder, KeepOut, KeepOutError
from tests.fixtures.fake_franky import JointWaypointMotion, fake_cell

PATH = np.stack(
    [
        Q_HOME + [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        Q_HOME + [0.2, -0.2, 0.0, 0.1, 0.0, 0.0, 0.0],
        Q_HOME + [-0.1, -0.2, 0.0, 0.1, 0.0, 0.2, 0.0],
    ]
)


@pytest.fixture
def cell():
    return fake_cell()


def _commanded(cell) -> list:
    return [m for _, m, _ in cell.arm.robot.moves if m.target is not None]


def test_the_arm_runs_a_path_as_one_waypoint_motion(cell):
    arm = cell.arm
    assert isinstance(arm, Arm)
    out = arm.move_joint_path(PATH, dynamics_factor=0.5)
    np.testing.assert_array_equal(out, PATH)
    (motion,) = _commanded(cell)
    assert isinstance(motion, JointWaypointMotion)
    np.testing.assert_array_equal([w.target for w in motion.waypoints], PATH)
    np.testing.assert_allclose(arm.state().q, PATH[-1])


@pytest.mark.parametrize(
    ("path", "match"),
    [
        (np.vstack([PATH, Q_HOME + [0, 0, 0, 0, 0, 2.95, 0]]), "waypoint 4/4: joint 6 .* above"),
        (PATH[:, :6], r"needs \(n, 7\) waypoints"),
        (np.zeros((0, 7)), r"needs \(n, 7\) waypoints"),
        (np.vstack([PATH, np.full(7, np.nan)]), "waypoint 4/4: joint target has non-finite"),
    ],
)
def test_a_path_with_a_waypoint_out_of_limits_is_refused_before_anything_moves(cell, path, match):
    with pytest.raises(MotionRefused, match=match):
        cell.arm.move_joint_path(path)
    assert _commanded(cell) == []


def test_a_stopped_cell_refuses_a_path(cell):
    cell.arm.latch.trip("test")
    with pytest.raises(MotionStopped, match="refused: the cell is stopped"):
        cell.arm.move_joint_path(PATH)
    assert _commanded(cell) == []


def test_the_guarded_arm_checks_every_segment_against_the_keepout(cell):
    swing = Q_HOME + [0.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # the arm turned 0.9 rad about z
    path = np.stack([PATH[0], swing, PATH[0]])
    tcp = cell.arm.kinematics.fk(swing)[:3, 3]  # a post where the hand is at the second one
    post = Cylinder("post", float(tcp[0]), float(tcp[1]), 0.03, 0.0, 2.0)
    guarded = GuardedArm(cell.arm, KeepOut([post], cell.arm.kinematics))
    with pytest.raises(KeepOutError, match=r"joint path segment 2/3: .* the post"):
        guarded.move_joint_path(path)
    assert _commanded(cell) == [] and len(guarded.refusals) == 1
    # the first segment alone is clear: that much is commanded
    np.testing.assert_array_equal(guarded.move_joint_path(path[:1]), path[:1])
    assert len(_commanded(cell)) == 1


def test_the_guarded_arm_refuses_limits_and_a_stop_first(cell):
    guarded = GuardedArm(cell.arm, KeepOut([], cell.arm.kinematics))
    with pytest.raises(MotionRefused, match="waypoint 1/1"):
        guarded.move_joint_path((Q_HOME + [3.0, 0, 0, 0, 0, 0, 0])[None])
    assert len(guarded.refusals) == 1
    cell.arm.latch.trip("test")
    with pytest.raises(MotionStopped, match="the cell is stopped"):
        guarded.move_joint_path(PATH)
    assert _commanded(cell) == []


@pytest.mark.parametrize("factor", [None, 0.6])
def test_the_guard_checks_the_path_franky_will_command_not_the_straight_line(cell, factor):
    from robot.arm.dynamics import commanded_path

    guarded = GuardedArm(cell.arm, KeepOut([], cell.arm.kinematics))
    checked = []
    real = guarded.checker.path_collision
    guarded.checker.path_collision = lambda path: checked.append(path) or real(path)
    q0, target = cell.arm.state().q, PATH[1]
    guarded.move_joints(target, dynamics_factor=factor)
    want = commanded_path(
        q0, target, factor or cell.arm.dynamics_factor, guarded.checker.robot.lever
    )
    assert len(checked) == 1 and len(want) > 10
    np.testing.assert_allclose(checked[0], want)
    guarded.move_joint_path(PATH[1:] + 0.05, dynamics_factor=factor)  # each step's own path
    pieces = [
        commanded_path(a, b, factor or cell.arm.dynamics_factor, guarded.checker.robot.lever)
        for a, b in zip([target, *(PATH[1:-1] + 0.05)], PATH[1:] + 0.05, strict=True)
    ]
    np.testing.assert_allclose(checked[1], np.vstack([pieces[0], *(p[1:] for p in pieces[1:])]))
