"""The carry to the bin with a fruit in the hand, on the default cell's layout: a branch between
the tree and the bin is gone round (every commanded segment clear of it, the held fruit
included), and with no way round the carry is refused; it is never commanded through."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.harvest.layout import CellLayout
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.planning.grasp import approach_rotation, plan_grasp
from robot.safety.clearance import shared_robot
from robot.safety.collision import MARGIN, CollisionChecker
from robot.safety.guarded import CollisionRefused, GuardedArm
from robot.safety.keepout import KeepOut
from robot.safety.world_model import WorldModel
from robot.sim.scenario import load_scenario
from tests.fixtures.fake_franky import fake_cell

R = 0.035
G = np.array([0.523, -0.171, 0.437])  # the default cell's fruit 1
BIN_CLEARANCE = 0.18  # m above the rim (the harvest's default)


@pytest.fixture(scope="module")
def layout():
    return CellLayout.from_scenario(load_scenario("default"))


@pytest.fixture(scope="module")
def kin():
    return FR3Kinematics()


def bin_pose(layout) -> np.ndarray:
    b = layout.bin_centre
    T = np.eye(4)
    T[:3, :3] = approach_rotation(np.array([b[0], b[1], 0.0]) / np.hypot(*b))
    T[:3, 3] = [b[0], b[1], layout.bin_top + BIN_CLEARANCE]
    return T


def ball(centre, radius: float) -> np.ndarray:
    d = np.arange(-radius, radius + 1e-9, 0.01)
    grid = np.stack(np.meshgrid(d, d, d), axis=-1).reshape(-1, 3)
    return np.asarray(centre) + grid[np.linalg.norm(grid, axis=1) <= radius]


def carrying(layout, kin, obstacle: np.ndarray):
    """A guarded arm at the end of fruit 1's pull, holding it, with ``obstacle`` (bark points)
    and the trunk in its world; the straight joint motion to the bin's configuration."""
    cell = fake_cell()
    keepout = KeepOut(layout.keep_out, kin)
    guarded = GuardedArm(cell.arm, keepout, robot=shared_robot())
    plan = plan_grasp(G)
    q_pre = kin.ik(plan.T_pregrasp, Q_PARK).q
    q_grasp = kin.ik(plan.T_grasp, q_pre).q
    q_pulled = kin.ik(plan.T_detach, q_grasp).q
    q_bin = kin.ik(bin_pose(layout), q_pulled, max_restarts=3).q
    world = WorldModel(rigid=obstacle, zones=keepout.zones, zone_margin=keepout.margin)
    guarded.checker.set_world(world)
    guarded.checker.hold(R, opening=2 * R)
    cell.arm.robot.q = q_pulled.copy()
    return cell, guarded, world, q_pulled, q_bin


def commanded(cell) -> list:
    return [m for _, m, _ in cell.arm.robot.moves if m.target is not None]


def test_the_carry_goes_round_a_branch_between_the_tree_and_the_bin(layout, kin):
    probe = carrying(layout, kin, np.empty((0, 3)))
    q0, q1 = probe[3], probe[4]
    # the branch where the held fruit passes half-way along the straight carry
    branch = ball(kin.fk(q0 + 0.5 * (q1 - q0))[:3, 3], 0.03)
    cell, guarded, world, q_pulled, q_bin = carrying(layout, kin, branch)
    assert not guarded.checker.segment_free(q_pulled, q_bin)  # the straight carry touches it
    guarded.move_to_pose(bin_pose(layout), q_hint=q_pulled)
    (move,) = commanded(cell)
    waypoints = np.array([w.target for w in move.waypoints])
    assert len(waypoints) >= 2 and len(guarded.detours) == 1
    np.testing.assert_allclose(kin.fk(waypoints[-1]), bin_pose(layout), atol=1e-3)
    # every commanded segment, from where the arm was, keeps half the margin at 200 samples
    fine = CollisionChecker(world, shared_robot(), margin=MARGIN / 2, carrying=R, opening=2 * R)
    for a, b in itertools.pairwise([q_pulled, *waypoints]):
        assert all(fine.config_free(a + s * (b - a)) for s in np.linspace(0, 1, 200))
    assert guarded.refusals == []
    assert guarded.planning_s == pytest.approx(guarded.detours[0].total_s, abs=2e-3)


def test_with_no_way_round_the_carry_is_refused_and_nothing_moves(layout, kin):
    T = bin_pose(layout)
    wall = ball(T[:3, 3], 0.06)  # the release pose inside a block of wood
    cell, guarded, _, q_pulled, _ = carrying(layout, kin, wall)
    with pytest.raises(CollisionRefused):
        guarded.move_to_pose(T, q_hint=q_pulled)
    assert commanded(cell) == [] and len(guarded.refusals) == 1
    assert guarded.planning_s > 0.0 and guarded.detours == []  # (the failed search counted)
