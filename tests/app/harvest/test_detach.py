"""Detaching: a stem that holds the straight pull gets the wrist twisted, either way round
(the guard refusing one before anything moves), and an attempt whose twists are both refused
ends on that refusal."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from app.harvest.config import TWIST_DEG
from localisation import geometry as g
from robot.planning.grasp import plan_grasp
from robot.safety.limits import LimitError
from tests.fixtures.phases import stand_in_phases

G = np.array([0.55, 0.0, 0.5])


class _Arm:
    """Pulls lag 35 mm until the wrist is twisted (the stem held); refuses the twists in
    ``refused`` (+1, −1: about the approach axis) as the guard does, before anything moves."""

    def __init__(self, plan, refused):
        self.plan, self.refused, self.moved, self.at = plan, set(refused), [], None

    def twist(self, T) -> float:
        rv = g.matrix_to_rotvec(T[:3, :3] @ self.plan.T_detach[:3, :3].T)
        return float(np.degrees(rv @ self.plan.axis))

    def move_linear(self, T, **kw):
        turn = self.twist(T)
        if turn and np.sign(turn) in self.refused:
            raise LimitError(f"linear path refused: the pull twisted {turn:+.0f}° has no IK")
        self.moved.append(round(turn))
        lag = 0.035 if not turn else 0.0
        self.at = T[:3, 3] - lag * self.plan.axis
        return T

    def wait_settled(self, **kw):
        return True

    def state(self):
        T = np.eye(4)
        T[:3, 3] = self.at
        return SimpleNamespace(T_base_tcp=T)


def _phases(arm):
    hand = SimpleNamespace(width=lambda: 0.07)
    return stand_in_phases(SimpleNamespace(gripper=hand, kinematics=None), arm)


def test_a_stem_that_holds_gets_the_wrist_twisted():
    plan = plan_grasp(G)
    arm = _Arm(plan, refused=())
    _phases(arm).detach(plan)
    assert arm.moved == [0, round(TWIST_DEG)]


def test_a_twist_the_guard_refuses_is_made_the_other_way_round():
    plan = plan_grasp(G)
    arm = _Arm(plan, refused={1.0})  # joint 7 has no room to turn the wrist this way
    _phases(arm).detach(plan)
    assert arm.moved == [0, -round(TWIST_DEG)]


def test_both_twists_refused_end_the_attempt_on_the_refusal():
    plan = plan_grasp(G)
    arm = _Arm(plan, refused={1.0, -1.0})
    with pytest.raises(LimitError, match="twisted -"):
        _phases(arm).detach(plan)
    assert arm.moved == [0]
