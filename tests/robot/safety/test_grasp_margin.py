"""The target's own branch: the hand closing on the fruit (and the fruit it pulls off) may come
to GRASP_MARGIN of the bark beside it; the arm, and the hand anywhere else, keep the margin."""

from __future__ import annotations

import numpy as np
import pytest

from robot.kinematics import Q_PARK
from robot.planning.grasp import plan_grasp
from robot.safety.collision import GRASP_MARGIN, MARGIN, CollisionChecker
from robot.safety.guarded import CollisionRefused, GuardedArm, path_collision
from robot.safety.keepout import KeepOut
from robot.safety.world_model import WorldModel
from tests.fixtures.fake_franky import fake_cell

R = 0.035  # m, the fruit's radius
# G 0.549 m out: the cells x ∈ [0.59, 0.60] m face the fruit's far side (0.584 m) 6 mm away
G = np.array([0.549, 0.0, 0.5])


def across(centre, half: float = 0.1) -> np.ndarray:
    """A branch along y through ``centre``, one point per centimetre cell."""
    return np.array([np.asarray(centre) + [0.0, y, 0.0] for y in np.arange(-half, half, 0.01)])


def behind() -> np.ndarray:
    return across([0.595, 0.0, 0.505])  # cells' near face 6 mm behind the fruit


def solve(kin, T: np.ndarray, seed: np.ndarray) -> np.ndarray:
    ik = kin.ik(T, seed)
    assert ik.success
    return ik.q


def commanded(cell) -> list:
    """Every motion the arm was asked for (joint, waypoint and linear ones)."""
    return [m for _, m, _ in cell.arm.robot.moves if type(m).__name__ != "JointVelocityMotion"]


def at(cell, q) -> None:
    cell.arm.robot.q = np.asarray(q, dtype=float).copy()


def test_a_grasp_on_a_fruit_with_bark_6_mm_behind_it_is_allowed(robot, kin):
    plan = plan_grasp(G)
    q_pre = solve(kin, plan.T_pregrasp, Q_PARK)
    q_grasp = solve(kin, plan.T_grasp, q_pre)
    seen = WorldModel(rigid=behind(), target=(G, R))
    assert [o.name for o in seen.objects] == ["branches", "target's branch"]
    cell = fake_cell()
    guarded = GuardedArm(cell.arm, KeepOut([], kin), robot=robot)
    guarded.checker.set_world(seen)
    at(cell, q_pre)
    guarded.move_linear(plan.T_grasp)  # in: the fingers are clear of it anyway
    at(cell, q_grasp)
    guarded.checker.hold(R, opening=2 * R)
    assert guarded.checker.config_free(q_grasp)  # the fruit 6 mm from its branch: allowed
    guarded.move_linear(plan.T_detach)  # and pulled off
    assert len(commanded(cell)) == 2 and guarded.refusals == []
    # without the target's allowance the held fruit is within the 10 mm margin there
    plain = CollisionChecker(WorldModel(rigid=behind()), robot, carrying=R, opening=2 * R)
    assert not plain.config_free(q_grasp)
    assert plain.collision(q_grasp).part == "held fruit"
    nearer = CollisionChecker(seen, robot, carrying=R, opening=2 * R)
    nearer.set_world(WorldModel(rigid=across([0.585, 0.0, 0.505]), target=(G, R)))
    assert not nearer.config_free(q_grasp)  # within GRASP_MARGIN (cells touching it): refused
    touched = nearer.collision(q_grasp)
    assert touched.name == "target's branch" and touched.margin == GRASP_MARGIN
    # and a refusal says the margin that pair keeps, not the checker's 10 mm
    why = path_collision(nearer, [q_pre, q_grasp])
    assert why.endswith("would touch the target's branch (margin 4 mm)"), why


def test_a_forearm_or_hand_crossing_a_branch_elsewhere_is_still_refused(robot, kin):
    plan = plan_grasp(G)
    q_pre = solve(kin, plan.T_pregrasp, Q_PARK)
    cell = fake_cell()
    guarded = GuardedArm(cell.arm, KeepOut([], kin), robot=robot, detours=None)
    # the forearm: an upright branch where the elbow passes on the joint move to the pre-grasp
    elbow = kin.link_poses(Q_PARK + 0.5 * (q_pre - Q_PARK))["link4"][:3, 3]
    upright = np.array([elbow + [0.0, 0.0, z] for z in np.arange(-0.08, 0.08, 0.01)])
    guarded.checker.set_world(WorldModel(rigid=upright, target=(G, R)))
    at(cell, Q_PARK)
    with pytest.raises(CollisionRefused, match=r"the link\d would touch the branches"):
        guarded.move_joints(q_pre)
    # the hand: a branch across the way in, 8 cm before G (beyond the target's reach)
    guarded.checker.set_world(WorldModel(rigid=across(G - [0.08, 0.0, 0.0]), target=(G, R)))
    at(cell, q_pre)
    with pytest.raises(CollisionRefused, match="would touch the branches"):
        guarded.move_linear(plan.T_grasp)
    assert commanded(cell) == [] and len(guarded.refusals) == 2


def test_only_the_hand_and_the_held_fruit_get_the_allowance(robot):
    world = WorldModel(rigid=behind(), target=(G, R), zones=[])
    checker = CollisionChecker(world, robot, carrying=R)
    own = next(k for k, o in enumerate(checker.objects) if o.own)
    other = next(k for k, o in enumerate(checker.objects) if not o.own)
    for part in ("fr3_hand", "fr3_leftfinger", "fr3_rightfinger", "held fruit"):
        assert checker.margin_of(part, own) == GRASP_MARGIN
        assert checker.margin_of(part, other) == MARGIN
    for i in range(8):
        assert checker.margin_of(f"fr3_link{i}", own) == MARGIN
    # between samples the allowed pairs keep half their margin, every other pair more than half
    # (the hand's group: the arm's group, which has no allowance, keeps half the margin)
    arm, hand = checker.keeps
    assert hand - (MARGIN - GRASP_MARGIN) == pytest.approx(GRASP_MARGIN / 2)
    assert arm == pytest.approx(MARGIN / 2) and hand >= MARGIN / 2
