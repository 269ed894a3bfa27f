"""The swept Franka Hand against obstacle points: what it runs into on a straight path."""

import numpy as np
import pytest

from localisation import geometry as g
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.planning.grasp import plan_grasp
from robot.safety.clearance import MIN_HITS, blocked, path_hits, without_arm

G = np.array([0.55, 0.0, 0.5])


def rod(a, b, n=60) -> np.ndarray:
    """Points along a branch's axis from ``a`` to ``b``."""
    return np.asarray(a, float) + np.linspace(0, 1, n)[:, None] * (np.subtract(b, a))


def test_a_branch_across_the_way_in_is_hit_one_beside_it_is_not():
    plan = plan_grasp(G)  # horizontal approach along +x; the fingers close along y
    across = rod(G + [-0.08, -0.15, 0.0], G + [-0.08, 0.15, 0.0])  # 8 cm before the fruit
    beside = rod(G + [-0.08, 0.0, 0.10], G + [-0.08, 0.0, 0.20])  # above the palm (±32 mm)
    assert path_hits(across, plan.T_pregrasp, plan.T_grasp) > 20
    assert path_hits(beside, plan.T_pregrasp, plan.T_grasp) == 0
    assert path_hits(np.empty((0, 3)), plan.T_pregrasp, plan.T_grasp) == 0


def test_the_stem_gap_between_the_fingers_is_free():
    plan = plan_grasp(G)
    between = rod(G + [0.0, 0.0, 0.036], G + [0.0, 0.0, 0.05])  # the stem, above the fruit
    assert path_hits(between, plan.T_pregrasp, plan.T_grasp) == 0


def test_a_branch_above_the_fruit_blocks_a_rising_pull_not_a_level_one():
    rising, level = plan_grasp(G, pull_up=0.10), plan_grasp(G, pull_up=0.0)
    over = rod(G + [-0.15, -0.1, 0.075], G + [-0.15, 0.1, 0.075])  # a branch up and in front
    assert path_hits(over, rising.T_grasp, rising.T_detach, carrying=0.035) > 0
    assert path_hits(over, level.T_grasp, level.T_detach, carrying=0.035) == 0


def test_the_held_fruit_counts_only_when_carrying():
    plan = plan_grasp(G, pull_up=0.0)
    ahead = np.array([G + [-0.2, 0.0, 0.0]])  # on the pull's line: in the palm's way anyway
    # beyond the fingertips (17 mm with the margin), inside the fruit they hold (35 + 8 mm)
    front = rod(G + [0.03, -0.01, 0.0], G + [0.03, 0.01, 0.0], 20)
    assert path_hits(ahead, plan.T_grasp, plan.T_detach) == 1
    assert path_hits(front, plan.T_grasp, plan.T_detach) == 0
    assert path_hits(front, plan.T_grasp, plan.T_detach, carrying=0.035) == 20


def test_a_few_stray_points_do_not_block():
    plan = plan_grasp(G)
    few = rod(G + [-0.08, -0.01, 0.0], G + [-0.08, 0.01, 0.0], MIN_HITS - 1)
    assert blocked(few, plan.T_pregrasp, plan.T_grasp) == 0
    assert blocked(None, plan.T_pregrasp, plan.T_grasp) == 0
    many = rod(G + [-0.08, -0.01, 0.0], G + [-0.08, 0.01, 0.0], MIN_HITS)
    assert blocked(many, plan.T_pregrasp, plan.T_grasp) == MIN_HITS


def test_a_turned_path_turns_the_hand_with_it():
    T0 = plan_grasp(G).T_grasp
    T1 = T0.copy()
    T1[:3, :3] = T0[:3, :3] @ g.rot_z(np.pi / 2)  # the fingers now close along base z
    wide = np.array([G + [0.0, 0.09, 0.0]])  # in the palm's span (y, ±103 mm) at the start only
    assert path_hits(wide, T0, T0) == 0  # the palm is behind the TCP ...
    palm = np.array([G + [-0.08, 0.09, 0.0]])
    assert path_hits(palm, T0, T0) == 1
    assert path_hits(palm, T1, T1) == 0  # ... and turned 90°, 90 mm aside is clear of it


@pytest.fixture(scope="module")
def kin():
    return FR3Kinematics()


def test_the_arm_is_not_its_own_obstacle(kin):
    links = [T[:3, 3] for T in kin.link_poses(Q_PARK).values()] + [kin.fk(Q_PARK)[:3, 3]]
    on_arm = np.array(links) + [0.0, 0.0, 0.05]
    far = np.array([[0.6, 0.3, 0.4], [0.55, -0.25, 0.7]])
    kept = without_arm(np.vstack([on_arm, far]), kin, Q_PARK)
    assert len(kept) == 2 and np.allclose(kept, far)


def test_a_straight_path_is_swept_exactly_where_two_centimetre_samples_miss_the_edges():
    from robot.safety.clearance import _poses, poses_hits

    rng = np.random.default_rng(0)
    missed_by_samples = 0
    for _ in range(40):
        start = g.look_at(G - rng.uniform([0.2, -0.1, -0.1], [0.4, 0.1, 0.1]), G)
        end = g.make_transform(start[:3, :3], G + rng.normal(0, 0.02, 3))  # a slanted way in
        points = G + rng.normal(0, 0.08, (600, 3))
        for carrying in (None, 0.035):
            exact = path_hits(points, start, end, carrying=carrying)
            fine = poses_hits(points, _poses(start, end, 0.0005), carrying=carrying)
            coarse = poses_hits(points, _poses(start, end, 0.02), carrying=carrying)
            assert abs(exact - fine) <= 1 and exact >= coarse  # (1: a point on a box's face)
            missed_by_samples += exact > coarse
    assert missed_by_samples > 10  # points grazing a finger's side between two samples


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
