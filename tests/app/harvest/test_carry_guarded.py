"""The carry to the bin, now asynchronous (the next view is planned meanwhile), is the guarded
arm's motion like any other: every segment of it, the held fruit included, is checked before
anything is commanded, so a branch between the tree and the bin is gone round or refused and
never commanded through; a stop during the carry halts the arm, latches the cell and keeps
the fruit in the hand."""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import pytest

from app.harvest.layout import CellLayout
from app.harvest.release import quickest_bin_pose
from robot.arm.base import MotionStopped
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.planning.grasp import plan_grasp
from robot.safety.clearance import shared_robot
from robot.safety.collision import MARGIN, CollisionChecker
from robot.safety.guarded import CollisionRefused, GuardedArm
from robot.safety.keepout import KeepOut
from robot.safety.world_model import WorldModel
from robot.sim.scenario import load_scenario
from tests.fixtures.fake_franky import fake_cell
from tests.fixtures.phases import stand_in_phases

G = np.array([0.55, 0.05, 0.55])  # the fruit just pulled off its stem
LAYOUT = CellLayout.from_scenario(load_scenario("default"))  # its bin (its trunk not used)


@pytest.fixture(scope="module")
def robot():
    return shared_robot()


def _carry(robot, *, detours: bool = True, motion_s: float = 0.002):
    """Phases on an in-memory cell, the arm where a pull ended, a fruit in the hand; the
    straight carry to the bin and a branch across the forearm's way there."""
    cell, kin = fake_cell(motion_s), FR3Kinematics()
    kw = {} if detours else {"detours": None}
    guarded = GuardedArm(cell.arm, KeepOut([], cell.kinematics), robot=robot, **kw)
    phases = stand_in_phases(cell, guarded, layout=LAYOUT)
    ik = kin.ik(plan_grasp(G).T_detach, Q_PARK)
    assert ik.success
    cell.arm.robot.q = ik.q.copy()
    cell.gripper._gripper.width = 0.068  # holding the fruit
    guarded.checker.hold(0.035, opening=0.068)
    _, q_bin = quickest_bin_pose(kin, LAYOUT, phases.config, ik.q)  # where the carry goes
    assert q_bin is not None
    mid = kin.link_poses(ik.q + 0.5 * (q_bin - ik.q))["link4"][:3, 3]
    branch = mid + np.linspace(-0.1, 0.1, 40)[:, None] * np.array([0.0, 0.0, 1.0])
    return cell, guarded, phases, ik.q, q_bin, branch


def _commanded(cell) -> list:
    return [m for _, m, _ in cell.arm.robot.moves if m.target is not None]


def test_a_branch_between_tree_and_bin_is_gone_round_segment_by_segment(robot):
    cell, guarded, phases, q0, q_bin, branch = _carry(robot)
    straight = CollisionChecker(WorldModel(rigid=branch), robot, margin=MARGIN / 2)
    straight.hold(0.035, opening=0.068)
    chord = [q0 + s * (q_bin - q0) for s in np.linspace(0, 1, 200)]
    assert not all(straight.config_free(q) for q in chord)  # the straight carry hits it
    guarded.checker.set_world(WorldModel(rigid=branch))
    marks = []
    phases.mark = marks.append
    phases.place()
    (move,) = _commanded(cell)  # one motion round it, ending over the bin
    waypoints = np.array([w.target for w in move.waypoints])
    assert len(waypoints) >= 2 and len(guarded.detours) == 1
    np.testing.assert_allclose(waypoints[-1], guarded.detours[-1].waypoints[-1])
    for a, b in itertools.pairwise([q0, *waypoints]):  # every segment, fruit in hand, clear
        assert all(straight.config_free(a + s * (b - a)) for s in np.linspace(0, 1, 200))
    assert marks == ["carry"] and guarded.refusals == []


def test_with_no_way_round_the_carry_is_refused_before_anything_moves(robot):
    cell, guarded, phases, *_, branch = _carry(robot, detours=False)
    guarded.checker.set_world(WorldModel(rigid=branch))
    with pytest.raises(CollisionRefused, match="joint motion refused"):
        phases.place()
    assert _commanded(cell) == [] and len(guarded.refusals) == 1
    assert cell.gripper._gripper.commands == []  # the hand still holds the fruit


def test_a_stop_during_the_carry_halts_latches_and_keeps_the_fruit(robot):
    cell, guarded, phases, q0, q_bin, _ = _carry(robot, motion_s=1.0)
    robot_ = cell.arm.robot
    threading.Timer(0.1, cell.arm.stop, args=("operator stop",)).start()
    t0 = time.monotonic()
    with pytest.raises(MotionStopped):
        phases.place()
    assert time.monotonic() - t0 < 2.5  # (the stand-in's hold after a stop takes 1 s)
    assert cell.latch.tripped and robot_.stops == 1
    assert not np.allclose(cell.arm.state().q, q_bin)  # halted short of the bin
    assert cell.gripper._gripper.commands == []  # never opened: the fruit is not dropped
    with pytest.raises(MotionStopped):  # and nothing moves until the operator releases it
        guarded.move_joints(q0)
    assert robot_.commanded_while_latched == []
