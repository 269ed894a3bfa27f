import json

import numpy as np
import pytest

from localisation import geometry as g
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.safety import limits

# Franka's published modified-DH table (Craig): a, d, alpha per joint, then the flange.
DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]
FLANGE_D = 0.107


def dh_flange(q: np.ndarray) -> np.ndarray:
    """Independent FK: T_{i-1,i} = RotX(α) TransX(a) RotZ(θ) TransZ(d)."""

    def link(a, d, alpha, theta):
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
        return np.array(
            [
                [ct, -st, 0, a],
                [st * ca, ct * ca, -sa, -d * sa],
                [st * sa, ct * sa, ca, d * ca],
                [0, 0, 0, 1],
            ]
        )

    T = np.eye(4)
    for (a, d, alpha), theta in zip(DH, q, strict=True):
        T = T @ link(a, d, alpha, theta)
    return T @ link(0.0, FLANGE_D, 0.0, 0.0)


@pytest.fixture(scope="module")
def kin():
    return FR3Kinematics()


def test_fk_matches_modified_dh_table(kin):
    rng = np.random.default_rng(42)
    worst = 0.0
    for _ in range(1000):
        q = rng.uniform(limits.Q_MIN, limits.Q_MAX)
        T_dh = dh_flange(q)
        T = kin.fk(q, "flange")
        worst = max(worst, float(np.abs(T[:3, 3] - T_dh[:3, 3]).max()))
        np.testing.assert_allclose(T[:3, :3], T_dh[:3, :3], atol=1e-9)
    assert worst < 1e-9, f"worst position difference {worst:.2e} m"


def test_hand_and_tcp_frames_follow_franka_hand_spec(kin):
    T_f = kin.fk(Q_HOME, "flange")
    T_h = kin.fk(Q_HOME, "hand")
    T_tcp = kin.fk(Q_HOME, "tcp")
    np.testing.assert_allclose(
        g.invert(T_f) @ T_h, g.make_transform(g.rot_z(-np.pi / 4)), atol=1e-12
    )
    np.testing.assert_allclose(
        g.invert(T_h) @ T_tcp, g.make_transform(t=[0, 0, 0.1034]), atol=1e-12
    )
    np.testing.assert_allclose(kin.T_flange_tcp, g.invert(T_f) @ T_tcp, atol=1e-12)


def test_fk_matches_real_panda_poses(real_file):
    cases = json.loads(real_file("panda_fk_vectors.json").read_text())["cases"]
    kin = FR3Kinematics(tcp_offset=0.103)  # panda-py's TCP
    for case in cases:
        q = np.array(case["q"])
        np.testing.assert_allclose(kin.fk(q, "tcp"), case["O_T_EE_hand_0.103"], atol=1e-9)
        np.testing.assert_allclose(kin.fk(q, "flange"), case["O_T_F_flange_derived"], atol=1e-9)


def test_eye_in_hand_pose_is_eq2(kin):
    T_flange_cam = g.make_transform(g.rot_z(0.3) @ g.rot_x(-0.2), [0.05, -0.03, 0.02])
    q = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])
    expected = dh_flange(q) @ T_flange_cam
    np.testing.assert_allclose(kin.eye_in_hand_pose(q, T_flange_cam), expected, atol=1e-9)


def test_jacobian_matches_finite_differences(kin):
    q = np.array([0.2, 0.3, -0.1, -1.8, 0.4, 2.0, -0.3])
    J = kin.jacobian(q)
    eps = 1e-7
    T0 = kin.fk(q)
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        T1 = kin.fk(q + dq)
        np.testing.assert_allclose((T1[:3, 3] - T0[:3, 3]) / eps, J[:3, i], atol=1e-5)
        w = g.matrix_to_rotvec(T1[:3, :3] @ T0[:3, :3].T) / eps
        np.testing.assert_allclose(w, J[3:, i], atol=1e-5)


def test_ik_reaches_random_reachable_poses(kin):
    rng = np.random.default_rng(7)
    n, ok = 1000, 0
    for _ in range(n):
        T = kin.fk(rng.uniform(limits.Q_MIN, limits.Q_MAX))
        r = kin.ik(T)
        assert np.all(r.q >= limits.Q_MIN) and np.all(r.q <= limits.Q_MAX), "IK left the limits"
        limits.check_joint_target(r.q)
        if r.success:
            T_r = kin.fk(r.q)
            assert np.linalg.norm(T_r[:3, 3] - T[:3, 3]) < 1e-4  # 0.1 mm
            assert np.degrees(g.rotation_error(T_r, T)) < 0.01
            ok += 1
    assert ok / n >= 0.99, f"IK reached {ok}/{n}"


def test_ik_stays_near_seed_for_small_moves(kin):
    q0 = np.array([0.1, -0.2, 0.05, -2.1, 0.0, 1.9, 0.7])
    T = kin.fk(q0)
    T[:3, 3] += [0.02, -0.01, 0.03]
    r = kin.ik(T, q0)
    assert r.success and r.restarts == 0
    assert np.abs(r.q - q0).max() < 0.2


def test_ik_reports_unreachable_target_without_raising(kin):
    T = g.make_transform(t=[2.0, 0.0, 0.5])
    r = kin.ik(T, max_restarts=3)
    assert not r.success
    assert "no configuration" in r.message
    assert np.all(r.q >= limits.Q_MIN) and np.all(r.q <= limits.Q_MAX)
    assert r.position_error > 0.5
    bad = kin.ik(np.full((4, 4), np.nan))
    assert not bad.success and "finite" in bad.message


def test_frame_names_are_checked(kin):
    with pytest.raises(ValueError, match="unknown frame"):
        kin.fk(Q_HOME, "elbow")
    with pytest.raises(ValueError, match="7 joint"):
        kin.fk(np.zeros(6))
