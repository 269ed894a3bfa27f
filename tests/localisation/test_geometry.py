import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from localisation import geometry as g
from localisation.types import Intrinsics

D415 = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
unit = st.floats(-1, 1, allow_nan=False)
vec3 = arrays(np.float64, 3, elements=finite)
rotvecs = arrays(np.float64, 3, elements=st.floats(-3.0, 3.0, allow_nan=False))
quats = arrays(np.float64, 4, elements=unit).filter(lambda q: np.linalg.norm(q) > 0.1)


def transforms():
    return st.builds(lambda r, t: g.make_transform(g.rotvec_to_matrix(r), t), rotvecs, vec3)


@given(
    uv=arrays(np.float64, (5, 2), elements=st.floats(0, 640, allow_nan=False)),
    z=arrays(np.float64, 5, elements=st.floats(0.05, 20, allow_nan=False)),
)
def test_deproject_then_project_round_trips(uv, z):
    p = g.deproject(D415, uv, z)
    np.testing.assert_allclose(p[:, 2], z)
    np.testing.assert_allclose(g.project(D415, p), uv, atol=1e-9)


@given(p=vec3.filter(lambda p: p[2] > 0.01))
def test_project_then_deproject_round_trips(p):
    uv = g.project(D415, p)
    np.testing.assert_allclose(g.deproject(D415, uv, p[2]), p, atol=1e-9)


@given(T=transforms(), p=vec3)
def test_projection_matches_paper_eq1(T, p):
    """Eq. 1: [u v w]ᵀ = [K 0] [R t; 0 1] [X Y Z 1]ᵀ, pixel = (u/w, v/w)."""
    p_cam = g.transform_points(T, p)
    if p_cam[2] < 0.01:
        return
    uvw = D415.K @ (T[:3, :3] @ p + T[:3, 3])
    np.testing.assert_allclose(g.project(D415, p_cam), uvw[:2] / uvw[2], rtol=1e-9, atol=1e-6)


def test_project_refuses_points_behind_camera():
    with pytest.raises(g.GeometryError, match="behind the camera"):
        g.project(D415, np.array([0.1, 0.0, -0.5]))
    with pytest.raises(g.GeometryError, match="non-finite"):
        g.project(D415, np.array([np.nan, 0.0, 0.5]))
    with pytest.raises(g.GeometryError, match="depth must be positive"):
        g.deproject(D415, np.array([10.0, 10.0]), 0.0)


def test_pixel_ray_through_principal_point_is_optical_axis():
    np.testing.assert_allclose(g.pixel_ray(D415, np.array([319.5, 239.5])), [0, 0, 1])
    r = g.pixel_ray(D415, np.array([[0.0, 0.0], [639.0, 479.0]]))
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0)


def test_depth_to_points_matches_deproject():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 2.0, (480, 640)).astype(np.float32)
    pts = g.depth_to_points(D415, depth)
    v, u = 123, 456
    np.testing.assert_allclose(pts[v, u], g.deproject(D415, np.array([u, v]), depth[v, u]))


def test_depth_to_points_on_a_pixel_grid_keeps_full_resolution_coordinates():
    depth = np.random.default_rng(1).uniform(0.3, 2.0, (480, 640)).astype(np.float32)
    every = g.depth_to_points(D415, depth)
    for stride in (2, 3):
        np.testing.assert_array_equal(
            g.depth_to_points(D415, depth, stride), every[::stride, ::stride]
        )


@given(T=transforms(), p=arrays(np.float64, (4, 3), elements=finite))
def test_transform_inverse_round_trips(T, p):
    np.testing.assert_allclose(g.invert(T) @ T, np.eye(4), atol=1e-9)
    back = g.transform_points(g.invert(T), g.transform_points(T, p))
    np.testing.assert_allclose(back, p, atol=1e-9)
    assert g.is_rigid(T)


@given(T1=transforms(), T2=transforms(), p=vec3)
def test_transform_composition_follows_naming_convention(T1, T2, p):
    # p_a = T_a_b p_b, p_b = T_b_c p_c  ⇒  p_a = (T_a_b T_b_c) p_c
    T_a_b, T_b_c = T1, T2
    direct = g.transform_points(T_a_b @ T_b_c, p)
    expected = g.transform_points(T_a_b, g.transform_points(T_b_c, p))
    np.testing.assert_allclose(direct, expected, atol=1e-12)


@given(r=rotvecs)
def test_rotvec_round_trips(r):
    R = g.rotvec_to_matrix(r)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    back = g.matrix_to_rotvec(R)
    np.testing.assert_allclose(g.rotvec_to_matrix(back), R, atol=1e-9)
    assert np.linalg.norm(back) <= np.pi + 1e-9
    if np.linalg.norm(r) < np.pi - 1e-6:
        np.testing.assert_allclose(back, r, atol=1e-8)


@given(q=quats)
def test_quaternion_round_trips(q):
    R = g.quat_to_matrix(q)
    q2 = g.matrix_to_quat(R)
    qn = q / np.linalg.norm(q)
    assert q2[0] >= 0
    assert min(np.linalg.norm(q2 - qn), np.linalg.norm(q2 + qn)) < 1e-9


@settings(max_examples=50)
@given(angle=st.floats(-np.pi, np.pi, allow_nan=False))
def test_axis_rotations_agree_with_rodrigues(angle):
    for axis, fn in zip(np.eye(3), (g.rot_x, g.rot_y, g.rot_z), strict=True):
        np.testing.assert_allclose(fn(angle), g.rotvec_to_matrix(axis * angle), atol=1e-12)
        assert g.rotation_angle(fn(angle)) == pytest.approx(abs(angle), abs=1e-9)


def test_rot_y_minus_60_points_fixed_camera_as_in_paper():
    # The paper's fixed camera: R_fix(−60°) about the base Y axis.
    R = g.rot_y(np.radians(-60))
    np.testing.assert_allclose(R @ [1, 0, 0], [0.5, 0, np.sqrt(3) / 2], atol=1e-12)


@given(eye=vec3, target=vec3)
def test_look_at_points_optical_axis_at_target(eye, target):
    d = target - eye
    if (
        np.linalg.norm(d) < 1e-3
        or np.linalg.norm(np.cross(d / np.linalg.norm(d), [0, 0, 1])) < 1e-3
    ):
        return
    T = g.look_at(eye, target)
    assert g.is_rigid(T)
    p_cam = g.transform_points(g.invert(T), target)
    np.testing.assert_allclose(p_cam[:2], 0, atol=1e-9)
    assert p_cam[2] > 0
    # image "up" (−y) has a non-negative component along world up
    assert -T[2, 1] >= -1e-12


def test_intrinsics_validate_and_scale():
    with pytest.raises(ValueError, match="focal"):
        Intrinsics(640, 480, 0.0, 600, 320, 240)
    k = Intrinsics.from_fov(640, 480, 42.0)
    assert k.fov_deg[1] == pytest.approx(42.0)
    k2 = k.scaled(1280, 960)
    assert k2.fx == pytest.approx(2 * k.fx)
    assert (k2.cx + 0.5) == pytest.approx(2 * (k.cx + 0.5))


@pytest.mark.parametrize(
    "edit",
    [
        lambda T: T @ np.diag([1.0, 1.0, -1.0, 1.0]),  # a reflection: det −1
        lambda T: T @ np.diag([1.001, 1.0, 1.0, 1.0]),  # a stretch
        lambda T: T + np.outer(np.eye(4)[3], [0, 0, 0.01, 0]),  # last row not 0 0 0 1
        lambda T: np.where(np.eye(4, dtype=bool), np.nan, T),  # not finite
        lambda T: T[:3],  # not 4×4
    ],
)
def test_a_transform_that_is_not_rigid_is_refused(edit):
    T = g.make_transform(g.rotvec_to_matrix(np.array([0.3, -1.1, 0.4])), [0.2, -0.1, 0.9])
    assert g.is_rigid(T)
    assert not g.is_rigid(edit(T))
