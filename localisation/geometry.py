"""Camera projection, homogeneous transforms and rotations.

Frames and units follow DESIGN.md: metres and radians; a transform ``T_a_b`` maps a point
expressed in frame ``b`` to frame ``a`` (``p_a = T_a_b @ p_b``); camera frames are OpenCV's
(x right, y down, z forward along the optical axis). Quaternions are ``(w, x, y, z)``.

Every function accepts a single point ``(3,)`` or a batch ``(N, 3)`` and returns the same rank.
"""

from __future__ import annotations

import math

import numpy as np

from localisation.types import Intrinsics

_EPS = 1e-12


class GeometryError(ValueError):
    """A geometric operation was given input it cannot handle (e.g. a point behind a camera)."""


# ----------------------------------------------------------------------------- projection


def project(intrinsics: Intrinsics, p_cam: np.ndarray) -> np.ndarray:
    """Project camera-frame points to pixels: the paper's Eq. 1 with ``[R|t]`` applied.

    Args:
        p_cam: ``(3,)`` or ``(N, 3)`` points in the camera frame, metres, ``z > 0``.
    Returns:
        ``(2,)`` or ``(N, 2)`` pixel coordinates ``(u, v)``.
    Raises:
        GeometryError: a point is on or behind the image plane, or not finite.
    """
    p = np.asarray(p_cam, dtype=np.float64)
    pts = np.atleast_2d(p)
    _check_points(pts, "p_cam")
    z = pts[:, 2]
    if np.any(z <= _EPS):
        i = int(np.argmax(z <= _EPS))
        raise GeometryError(f"point {i} is behind the camera (z = {z[i]:.4g} m); cannot project")
    uv = np.empty((len(pts), 2))
    uv[:, 0] = intrinsics.fx * pts[:, 0] / z + intrinsics.cx
    uv[:, 1] = intrinsics.fy * pts[:, 1] / z + intrinsics.cy
    return uv[0] if p.ndim == 1 else uv


def deproject(intrinsics: Intrinsics, uv: np.ndarray, depth: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`project`: pixel plus depth along the optical axis → camera-frame point.

    Args:
        uv: ``(2,)`` or ``(N, 2)`` pixel coordinates.
        depth: metres along the optical axis (the camera-frame ``z``), ``> 0``; scalar or ``(N,)``.
    Returns:
        ``(3,)`` or ``(N, 3)`` points in the camera frame, metres.
    """
    uv_arr = np.asarray(uv, dtype=np.float64)
    uvs = np.atleast_2d(uv_arr)
    if uvs.shape[-1] != 2:
        raise GeometryError(f"uv must have shape (2,) or (N, 2), got {uv_arr.shape}")
    z = np.broadcast_to(np.asarray(depth, dtype=np.float64), (len(uvs),))
    if not (np.all(np.isfinite(uvs)) and np.all(np.isfinite(z))):
        raise GeometryError("uv and depth must be finite")
    if np.any(z <= 0):
        raise GeometryError(f"depth must be positive, got min {z.min():.4g} m")
    out = np.empty((len(uvs), 3))
    out[:, 0] = (uvs[:, 0] - intrinsics.cx) / intrinsics.fx * z
    out[:, 1] = (uvs[:, 1] - intrinsics.cy) / intrinsics.fy * z
    out[:, 2] = z
    return out[0] if uv_arr.ndim == 1 else out


def pixel_ray(intrinsics: Intrinsics, uv: np.ndarray) -> np.ndarray:
    """Unit direction(s) in the camera frame of the ray(s) through pixel(s) ``uv``."""
    p = deproject(intrinsics, uv, 1.0)
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def depth_to_points(intrinsics: Intrinsics, depth: np.ndarray, stride: int = 1) -> np.ndarray:
    """Back-project a whole depth image: ``(H, W)`` metres → ``(H, W, 3)`` camera-frame points;
    with ``stride``, only every ``stride``-th row and column (``depth[::stride, ::stride]``'s
    pixels, at their full-resolution coordinates).

    Pixels without depth (0) give ``(0, 0, 0)``.
    """
    h, w = depth.shape
    if (w, h) != (intrinsics.width, intrinsics.height):
        raise GeometryError(
            f"depth is {w}×{h} but intrinsics are {intrinsics.width}×{intrinsics.height}"
        )
    if stride < 1:
        raise GeometryError(f"stride must be ≥ 1, got {stride}")
    u = np.arange(0, w, stride, dtype=np.float64)[None, :]
    v = np.arange(0, h, stride, dtype=np.float64)[:, None]
    z = depth[::stride, ::stride].astype(np.float64)
    return np.stack(
        [(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z],
        axis=-1,
    )


# ----------------------------------------------------------------------------- transforms


def make_transform(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """A 4×4 homogeneous transform from a 3×3 rotation and a translation (metres)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (``T_b_a`` from ``T_a_b``), exact for orthonormal R."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def transform_points(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply ``T_a_b`` to ``(3,)`` or ``(N, 3)`` points in frame ``b``; returns them in ``a``."""
    arr = np.asarray(p, dtype=np.float64)
    pts = np.atleast_2d(arr)
    out = pts @ T[:3, :3].T + T[:3, 3]
    return out[0] if arr.ndim == 1 else out


def rotate_vectors(T_or_R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate directions (no translation) by a 3×3 rotation or the rotation part of a 4×4."""
    R = T_or_R[:3, :3]
    arr = np.asarray(v, dtype=np.float64)
    out = np.atleast_2d(arr) @ R.T
    return out[0] if arr.ndim == 1 else out


def is_rigid(T: np.ndarray, tol: float = 1e-6) -> bool:
    """True when ``T`` is a finite 4×4 rigid transform (orthonormal, det +1, last row 0 0 0 1).

    Each entry of ``R Rᵀ`` and of the last row is compared as np.allclose does
    (``|a − b| ≤ tol + 1e-5 |b|``). In scalars: a dozen numpy calls on 4×4 arrays cost more
    than the arithmetic, and this runs for every fruit in every perception cycle.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        return False
    rows = T.tolist()
    if not all(math.isfinite(x) for row in rows for x in row):
        return False
    (a, b, c, _), (d, e, f, _), (g, h, i, _), last = rows
    R = ((a, b, c), (d, e, f), (g, h, i))
    for m in range(3):
        for n in range(m, 3):
            dot = R[m][0] * R[n][0] + R[m][1] * R[n][1] + R[m][2] * R[n][2]
            want = 1.0 if m == n else 0.0
            if abs(dot - want) > tol + 1e-5 * want:
                return False
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return abs(det - 1.0) < tol and all(
        abs(x - y) <= tol + 1e-5 * y for x, y in zip(last, (0.0, 0.0, 0.0, 1.0), strict=True)
    )


# ----------------------------------------------------------------------------- rotations


def rot_x(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about x."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about y (the paper's R_fix(−60°) is ``rot_y(-π/3)``)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]×``."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: axis-angle vector (radians) → rotation matrix."""
    w = np.asarray(rotvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(w))
    K = skew(w)
    if theta < 1e-8:  # second-order Taylor expansion
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K @ K


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Inverse Rodrigues: rotation matrix → axis-angle vector with angle in ``[0, π]``."""
    q = matrix_to_quat(R)
    w, xyz = q[0], q[1:]
    if w < 0:
        w, xyz = -w, -xyz
    s = float(np.linalg.norm(xyz))
    if s < 1e-12:
        return 2.0 * xyz  # small angle: θ ≈ 2 sin(θ/2)
    angle = 2.0 * np.arctan2(s, w)
    return xyz / s * angle


def rotation_angle(R: np.ndarray) -> float:
    """The angle (radians, ``[0, π]``) of a rotation, robust near 0 and π."""
    return float(np.linalg.norm(matrix_to_rotvec(R)))


def rotation_error(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (radians) of the rotation taking ``R_b`` to ``R_a``."""
    return rotation_angle(np.asarray(R_a)[:3, :3].T @ np.asarray(R_b)[:3, :3])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` → rotation matrix (the quaternion is normalised)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix → unit quaternion ``(w, x, y, z)`` with ``w ≥ 0`` (Shepperd's method)."""
    m = np.asarray(R, dtype=np.float64)[:3, :3]
    tr = np.trace(m)
    diag = np.diag(m)
    k = int(np.argmax([tr, *diag]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    else:
        i = k - 1
        j, k2 = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k2, k2])
        q = np.empty(4)
        q[0] = (m[k2, j] - m[j, k2]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k2] = (m[k2, i] + m[i, k2]) / s
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_base_cam`` of an OpenCV camera at ``eye`` whose optical axis points at ``target``.

    The image's "up" (−y of the camera) is as close to ``up`` as possible.
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    n = np.linalg.norm(z)
    if n < _EPS:
        raise GeometryError("look_at: eye and target coincide")
    z /= n
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise GeometryError("look_at: viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye)


def _check_points(pts: np.ndarray, name: str) -> None:
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise GeometryError(f"{name} must have shape (3,) or (N, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise GeometryError(f"{name} has non-finite coordinates")
