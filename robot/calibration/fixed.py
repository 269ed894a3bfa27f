"""Extrinsics of the fixed camera, ``T_base_cam``, from board corners whose base-frame positions
the arm gives.

The board is placed in the fixed camera's view; the calibrated eye-in-hand camera looks at it
from several arm poses, which puts every corner in the base frame (``T_base_flange · X ·
T_cam_board``, averaged over the views); the fixed camera's pixels of the same corners then give
its pose by PnP. Several placements spread the points through the camera's field and depth, which
is what pins the rotation down: a single frontal board leaves ~0.3° of tilt ambiguity, 5 mm of
position at 1 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from localisation import geometry as g
from localisation.types import Intrinsics
from robot.calibration.board import board_pose
from robot.calibration.handeye import CalibrationError

MIN_POINTS = 12


@dataclass(frozen=True)
class FixedSolution:
    T_base_cam: np.ndarray
    rms_px: float  # reprojection error of the base-frame corners
    max_px: float
    points: int
    placements: int


def solve_fixed(
    points_base: np.ndarray, pixels: np.ndarray, intrinsics: Intrinsics, placements: int
) -> FixedSolution:
    """``T_base_cam`` from corners in the base frame and where the fixed camera saw them."""
    P = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if len(P) != len(uv):
        raise CalibrationError(f"{len(P)} corner positions but {len(uv)} pixels")
    if len(P) < MIN_POINTS:
        raise CalibrationError(
            f"the fixed camera saw {len(P)} usable board corners, at least {MIN_POINTS} needed"
        )
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(uv))):
        raise CalibrationError("corner positions or pixels contain NaN or infinite values")
    T_cam_base, rms = board_pose(P, uv, intrinsics)
    proj = g.project(intrinsics, g.transform_points(T_cam_base, P))
    max_px = float(np.linalg.norm(proj - uv, axis=1).max())
    return FixedSolution(g.invert(T_cam_base), rms, max_px, len(P), placements)
