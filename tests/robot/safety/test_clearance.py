"""The hand alone along straight TCP paths (the planner's first look at a way in or out), the
whole robot along their IK, and the arm's self-filter."""

import numpy as np
import pytest

from localisation import geometry as g
from robot.kinematics import Q_HOME, Q_PARK, FR3Kinematics
from robot.planning.grasp import plan_grasp
from robot.safety.clearance import Clearance, hand_hits, line, shared_robot, sweep, without_arm
from robot.safety.world_model import WorldModel

G = np.array([0.55, 0.0, 0.5])
RADIUS = 0.035


def rod(a, b, n=60) -> np.ndarray:
    """Points along a branch's axis from ``a`` to ``b``."""
    return np.asarray(a, float) + np.linspace(0, 1, n)[:, None] * (np.subtract(b, a))


def clearance(rigid=None, fruit=None) -> Clearance:
    return Clearance.of(WorldModel(rigid=rigid, fruit=fruit), RADIUS, shared_robot())


def test_a_branch_across_the_way_in_is_hit_one_beside_it_is_not():
    plan = plan_grasp(G)  # horizontal approach along +x; the fingers close along y
    across = rod(G + [-0.08, -0.15, 0.0], G + [-0.08, 0.15, 0.0])  # 8 cm before the fruit
    beside = rod(G + [-0.08, 0.0, 0.10], G + [-0.08, 0.0, 0.20])  # 10 cm above the palm
    way_in = sweep(plan.T_pregrasp, plan.T_grasp)
    assert hand_hits(clearance(across).empty, way_in)["rigid"] > 5
    assert hand_hits(clearance(beside).empty, way_in)["rigid"] == 0
    assert hand_hits(clearance().empty, way_in) == {"rigid": 0, "fruit": 0, "zone": 0}


def test_the_stem_gap_between_the_fingers_is_free():
    plan = plan_grasp(G)
    between = rod(G + [0.0, 0.0, 0.036], G + [0.0, 0.0, 0.06])  # the stem, above the fruit
    assert hand_hits(clearance(between).empty, sweep(plan.T_pregrasp, plan.T_grasp))["rigid"] == 0


def test_a_branch_above_the_fruit_blocks_a_rising_pull_not_a_level_one():
    rising, level = plan_grasp(G, pull_up=0.10), plan_grasp(G, pull_up=0.0)
    over = rod(G + [-0.15, -0.1, 0.085], G + [-0.15, 0.1, 0.085])  # a branch up and in front
    c = clearance(over)
    assert hand_hits(c.holding, sweep(rising.T_grasp, rising.T_detach))["rigid"] > 0
    assert hand_hits(c.holding, sweep(level.T_grasp, level.T_detach))["rigid"] == 0


def test_the_held_fruit_counts_only_when_carrying():
    plan = plan_grasp(G, pull_up=0.0)
    # beyond the fingertips, inside the fruit they hold (35 mm + the margin)
    front = rod(G + [0.03, -0.01, 0.0], G + [0.03, 0.01, 0.0], 20)
    c = clearance(front)
    pull = sweep(plan.T_grasp, plan.T_detach)
    assert hand_hits(c.empty, pull)["rigid"] == 0
    assert hand_hits(c.holding, pull)["rigid"] > 0
    q = FR3Kinematics().ik(plan.T_grasp, Q_HOME).q  # and the whole robot at the grasp
    assert c.empty.config_free(q) and not c.holding.config_free(q)
    assert str(c.holding.collision(q)) == "the held fruit would touch the branches"


def test_a_turned_hand_turns_with_its_pose():
    T0 = plan_grasp(G).T_grasp
    T1 = T0.copy()
    T1[:3, :3] = T0[:3, :3] @ g.rot_z(np.pi / 2)  # the fingers now close along base z
    palm = rod(G + [-0.08, 0.085, -0.01], G + [-0.08, 0.085, 0.01], 3)  # in the palm's span
    c = clearance(palm)
    assert hand_hits(c.empty, [T0])["rigid"] > 0
    assert hand_hits(c.empty, [T1])["rigid"] == 0  # turned 90°, 85 mm aside is clear of it


def test_other_fruit_are_counted_apart_from_the_tree():
    plan = plan_grasp(G)
    across = rod(G + [-0.08, -0.15, 0.0], G + [-0.08, 0.15, 0.0])
    hits = hand_hits(clearance(fruit=across).empty, sweep(plan.T_pregrasp, plan.T_grasp))
    assert hits["rigid"] == 0 and hits["fruit"] > 5


def test_a_straight_path_is_checked_along_its_ik():
    plan = plan_grasp(G)
    kin = FR3Kinematics()
    q = kin.ik(plan.T_pregrasp, Q_HOME).q
    c = clearance(rod(G + [-0.08, -0.15, 0.0], G + [-0.08, 0.15, 0.0]))
    path = c.empty.tcp_path(line(plan.T_pregrasp, plan.T_grasp), q)
    assert len(path) == 11
    np.testing.assert_allclose(kin.fk(path[-1]), plan.T_grasp, atol=1e-3)  # (IK to 0.1 mm)
    assert not c.empty.tcp_path_free(line(plan.T_pregrasp, plan.T_grasp), q)
    assert clearance().empty.tcp_path_free(line(plan.T_pregrasp, plan.T_grasp), q)
    far = g.make_transform(np.eye(3), [3.0, 0.0, 0.5])  # out of reach: no IK, not free
    assert not c.empty.tcp_path_free([far], q)
    with pytest.raises(ValueError, match="no IK solution"):
        c.empty.tcp_path([far], q)


def test_the_arm_is_not_its_own_obstacle(kin):
    links = [T[:3, 3] for T in kin.link_poses(Q_PARK).values()] + [kin.fk(Q_PARK)[:3, 3]]
    on_arm = np.array(links) + [0.0, 0.0, 0.05]
    far = np.array([[0.6, 0.3, 0.4], [0.55, -0.25, 0.7]])
    kept = without_arm(np.vstack([on_arm, far]), kin, Q_PARK)
    assert len(kept) == 2 and np.allclose(kept, far)


def test_a_turning_path_turns_about_one_axis_at_a_constant_rate():
    from robot.safety.motion_checks import interpolated

    start = g.look_at(G - [0.3, 0.0, 0.0], G)
    end = g.make_transform(g.rot_z(0.6) @ start[:3, :3], G)
    poses = interpolated(start, end, 9)
    turn = g.matrix_to_rotvec(end[:3, :3] @ start[:3, :3].T)
    for k, T in enumerate(poses, 1):  # Rodrigues' formula at k/9 of the turn, one at a time
        np.testing.assert_allclose(T[:3, :3], g.rotvec_to_matrix(k / 9 * turn) @ start[:3, :3])
        np.testing.assert_allclose(T[:3, 3], start[:3, 3] + k / 9 * (G - start[:3, 3]))
    np.testing.assert_allclose(poses[-1], end, atol=1e-12)
