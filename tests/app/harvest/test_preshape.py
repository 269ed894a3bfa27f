"""The hand goes in opened to the fruit it is after: the localiser's fitted size plus a margin
either side, never wider than the Franka Hand opens; the planner ranks the ways in, and the
guarded arm checks the motions, with the fingers at that width."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from app.harvest.config import HarvestConfig
from robot.planning.grasp import plan_grasp
from robot.safety.clearance import Clearance, sweep
from robot.safety.limits import HAND_MAX_WIDTH
from robot.safety.world_model import WorldModel
from tests.fixtures.phases import stand_in_phases


def test_the_opening_is_the_fitted_width_and_a_margin_up_to_the_hands():
    cfg = HarvestConfig()
    assert cfg.opening_for(0.025) == pytest.approx(2 * (0.025 + cfg.preshape_margin))  # 66 mm
    assert cfg.opening_for(0.035) == HAND_MAX_WIDTH  # a 70 mm orange: fully, as before
    assert cfg.opening_for(None) == HAND_MAX_WIDTH  # a method that fits no size
    assert cfg.opening_for(float("nan")) == HAND_MAX_WIDTH


def test_the_planner_ranks_the_way_in_with_the_fingers_at_that_width():
    """A branch 62 mm beside a 50 mm fruit, at the fingertips: the open hand's finger is
    within the margin of it, the pre-shaped one clear of most of it."""
    G = np.array([0.55, 0.0, 0.55])
    plan = plan_grasp(G)
    branch = np.array([G + [dx, 0.0625, 0.0] for dx in (-0.01, 0.0, 0.01)])
    way_in = sweep(plan.T_pregrasp, plan.T_grasp)
    world = WorldModel(rigid=branch)
    full = Clearance.of(world, 0.025, None, HAND_MAX_WIDTH).empty_hand.hits(way_in)["rigid"]
    opening = HarvestConfig().opening_for(0.025)
    narrow = Clearance.of(world, 0.025, None, opening).empty_hand.hits(way_in)["rigid"]
    assert full > 0 and narrow < full, (full, narrow)


class _Hand:
    def __init__(self, width: float):
        self.w, self.moves = width, []

    def width(self) -> float:
        return self.w

    def move(self, width: float) -> float:
        self.moves.append(width)
        self.w = width
        return width


def _phases(hand: _Hand):
    held = []
    checker = SimpleNamespace(hold=lambda radius, opening: held.append((radius, opening)))
    cell = SimpleNamespace(gripper=hand, kinematics=None)
    phases = stand_in_phases(cell, SimpleNamespace(checker=checker))
    return phases, held


def test_the_hand_is_pre_shaped_and_checked_at_that_width_before_it_goes_in():
    hand = _Hand(HAND_MAX_WIDTH)
    phases, held = _phases(hand)
    phases.opening = HarvestConfig().opening_for(0.025)
    phases.preshape()
    assert hand.moves == [phases.opening] and held == [(None, phases.opening)]
    hand.w = phases.opening + 0.001  # already about that wide: not moved again
    phases.preshape()
    assert hand.moves == [phases.opening] and held[-1] == (None, phases.opening)
