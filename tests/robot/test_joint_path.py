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
