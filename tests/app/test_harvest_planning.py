"""Grasp planning for the harvest loop (pure: kinematics only)."""

import numpy as np
import pytest

from app.harvest.planning import PlanError, plan_pick, straight_in
from robot.grasp import plan_grasp
from robot.keepout import Cylinder, KeepOut
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.limits import Workspace
from robot.motion_checks import check_linear_path


@pytest.fixture(scope="module")
def kin():
    return FR3Kinematics()


def test_plan_has_continuous_straight_paths(kin):
    ko, ws = KeepOut([], kin), Workspace()
    for G in ([0.55, -0.18, 0.60], [0.50, 0.23, 0.42], [0.52, 0.05, 0.37]):
        plan = plan_pick(kin, ko, ws, np.array(G), Q_PARK)
        check_linear_path(kin, ws, plan.q_pregrasp, plan.T_grasp)  # raises if not
        assert np.linalg.norm(kin.fk(plan.q_pregrasp)[:3, 3] - plan.T_pregrasp[:3, 3]) < 1e-3
        assert plan.axis[2] <= 0  # horizontal, or tilted down for a low fruit


def test_plan_refused_next_to_the_trunk(kin):
    ko = KeepOut([Cylinder("tree trunk", 0.62, 0.0, 0.06, 0.0, 1.1)], kin)
    with pytest.raises(PlanError, match="tree trunk") as e:
        plan_pick(kin, ko, Workspace(), np.array([0.55, 0.0, 0.55]), Q_PARK)
    assert not e.value.unreachable  # a refusal, not out of reach


def test_straight_in_only_from_the_approach_line(kin):
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), np.array([0.55, 0.0, 0.55]), Q_PARK)
    T = kin.fk(plan.q_pregrasp)
    assert straight_in(kin, Workspace(), plan, plan.q_pregrasp, T)
    T_off = T.copy()
    T_off[:3, 3] += [0.0, 0.05, 0.0]
    assert not straight_in(kin, Workspace(), plan, plan.q_pregrasp, T_off)


def test_a_blocked_approach_is_not_tried_again(kin):
    G = np.array([0.55, -0.1, 0.5])
    first = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    second = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, avoid=[first.axis])
    assert np.degrees(np.arccos(np.clip(first.axis @ second.axis, -1, 1))) > 12.0
    assert np.allclose(second.T_grasp[:3, 3], G)  # still a grasp at G
    with pytest.raises(PlanError, match="blocked"):
        every = [
            plan_grasp(G, pitch_deg=p, yaw_deg=y).axis for p in (0, 20, 35) for y in (0, 25, -25)
        ]
        plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, avoid=every)


def test_a_turned_approach_turns_about_the_vertical():
    G = np.array([0.5, 0.0, 0.5])
    plan = plan_grasp(G, yaw_deg=25.0)
    assert np.allclose(plan.axis, [np.cos(np.radians(25)), np.sin(np.radians(25)), 0.0])
    assert np.allclose(plan.T_pregrasp[:3, 3], G - 0.15 * plan.axis)
