"""Hand-eye calibration of the eye-in-hand camera: ``T_flange_cam`` from (flange, board) pairs.

With the board fixed in the world and the arm at poses i, ``T_base_board`` is the same for all:
``T_base_flange_i · X · T_cam_board_i = const``, the classic AX = XB problem. OpenCV's
``calibrateHandEye`` solves it by five methods (Tsai–Lenz, Park–Martin, Horaud, Andreff,
Daniilidis); :func:`solve_hand_eye` runs them all and scores each by how well the board stays
put in the base frame (the residual a person can check in millimetres and degrees).

Hand-eye needs rotation about at least two different axes; poses that only translate, or
rotate about one axis, leave X undetermined and are refused with :class:`DegenerateMotion`
instead of returning a wrong transform.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from localisation import geometry as g

METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ORTHONORMAL_TOL = 1e-3  # rounding in a pose file, not a wrong matrix
MIN_POSES = 3  # the mathematical minimum; the routine's default is far above it
MIN_ROTATION_DEG = 5.0  # the largest relative rotation must be at least this
MIN_AXIS_SPREAD = 0.1  # 2nd/1st singular value of the rotation axes (0: all parallel)


class CalibrationError(ValueError):
    """The data cannot give a trustworthy calibration; the message says why."""


class DegenerateMotion(CalibrationError):
    """The arm's motions do not rotate enough, or only about one axis."""


@dataclass(frozen=True)
class Residuals:
    """How far each pose's ``T_base_board`` is from their mean: RMS and max."""

    rotation_deg_rms: float
    rotation_deg_max: float
    translation_mm_rms: float
    translation_mm_max: float

    def as_dict(self) -> dict[str, float]:
        return dict(vars(self))


@dataclass(frozen=True)
class HandEyeSolution:
    method: str
    T_flange_cam: np.ndarray
    residuals: Residuals


@dataclass(frozen=True)
class HandEyeResult:
    best: HandEyeSolution
    solutions: dict[str, HandEyeSolution]  # every method, by name
    T_base_board: np.ndarray  # the board's pose given by the best solution (mean over poses)


def _as_poses(name: str, poses: Sequence[np.ndarray]) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise CalibrationError(f"{name}: expected a list of 4×4 transforms, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{name}: contains NaN or infinite values")
    R = arr[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((err > ORTHONORMAL_TOL) | (np.linalg.det(R) < 0))
    if len(bad):
        raise CalibrationError(
            f"{name}: pose {int(bad[0])} does not hold a rotation matrix "
            f"(|RᵀR − I| = {err[bad[0]]:.2g})"
        )
    U, _, Vt = np.linalg.svd(R)  # files print rotations to a few digits: re-orthonormalise
    arr[:, :3, :3] = U @ Vt
    return arr


def check_motion_diversity(T_base_flange: np.ndarray) -> None:
    """Refuse pose sets that cannot determine the hand-eye rotation."""
    n = len(T_base_flange)
    if n < MIN_POSES:
        raise CalibrationError(f"hand-eye calibration needs at least {MIN_POSES} poses, got {n}")
    axes, angles = [], []
    for i in range(n):
        for j in range(i + 1, n):
            R = T_base_flange[i, :3, :3].T @ T_base_flange[j, :3, :3]
            rv = g.matrix_to_rotvec(R)
            angle = float(np.linalg.norm(rv))
            angles.append(angle)
            if angle > np.radians(MIN_ROTATION_DEG / 2):
                axes.append(rv / angle)
    largest = np.degrees(max(angles))
    if largest < MIN_ROTATION_DEG:
        raise DegenerateMotion(
            f"the poses hardly rotate the flange (largest relative rotation {largest:.2f}° < "
            f"{MIN_ROTATION_DEG}°): hand-eye calibration needs rotations, not only translations"
        )
    s = np.linalg.svd(np.array(axes), compute_uv=False)
    spread = float(s[1] / s[0]) if len(s) > 1 else 0.0
    if spread < MIN_AXIS_SPREAD:
        raise DegenerateMotion(
            f"all the flange's rotations are about one axis (axis spread {spread:.3f} < "
            f"{MIN_AXIS_SPREAD}): rotate about at least two different axes"
        )


def board_residuals(T_base_board: np.ndarray) -> tuple[np.ndarray, Residuals]:
    """Mean of a set of board poses (chordal mean rotation) and the spread about it."""
    t_mean = T_base_board[:, :3, 3].mean(axis=0)
    U, _, Vt = np.linalg.svd(T_base_board[:, :3, :3].sum(axis=0))
    R_mean = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    rot = np.array([np.degrees(g.rotation_angle(R_mean.T @ T[:3, :3])) for T in T_base_board])
    trans = np.linalg.norm(T_base_board[:, :3, 3] - t_mean, axis=1) * 1e3
    res = Residuals(
        float(np.sqrt(np.mean(rot**2))),
        float(rot.max()),
        float(np.sqrt(np.mean(trans**2))),
        float(trans.max()),
    )
    return g.make_transform(R_mean, t_mean), res


def solve_hand_eye(
    T_base_flange: Sequence[np.ndarray],
    T_cam_board: Sequence[np.ndarray],
    methods: Sequence[str] = tuple(METHODS),
) -> HandEyeResult:
    """``T_flange_cam`` by every method in ``methods``; the best is the one whose board stays
    most still in the base frame (translation RMS, then rotation RMS)."""
    A = _as_poses("T_base_flange", T_base_flange)
    B = _as_poses("T_cam_board", T_cam_board)
    if len(A) != len(B):
        raise CalibrationError(f"{len(A)} flange poses but {len(B)} board poses")
    unknown = sorted(set(methods) - set(METHODS))
    if unknown or not methods:
        raise CalibrationError(f"unknown hand-eye method(s) {unknown}; known: {list(METHODS)}")
    check_motion_diversity(A)
    solutions = {}
    for name in methods:
        R, t = cv2.calibrateHandEye(
            list(A[:, :3, :3]), list(A[:, :3, 3]), list(B[:, :3, :3]), list(B[:, :3, 3]),
            method=METHODS[name],
        )  # fmt: skip
        X = g.make_transform(R, t.ravel())
        if not np.all(np.isfinite(X)):
            raise CalibrationError(f"hand-eye method {name} returned no solution")
        _, res = board_residuals(A @ X @ B)
        solutions[name] = HandEyeSolution(name, X, res)
    best = min(
        solutions.values(),
        key=lambda s: (s.residuals.translation_mm_rms, s.residuals.rotation_deg_rms),
    )
    T_board, _ = board_residuals(A @ best.T_flange_cam @ B)
    return HandEyeResult(best, solutions, T_board)
