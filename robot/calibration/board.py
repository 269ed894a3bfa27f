"""The calibration target: a ChArUco board, its image, and its detection in a camera frame.

A ChArUco board is a chessboard whose white squares carry ArUco markers, so every corner has an
id: a partial view still gives a pose, and the pose has no 180° ambiguity. The board frame is
OpenCV's: origin at the board's top-left outer corner, x along the rows (image right), y down
the columns, z into the board (the printed face looks along −z).

The default board (7 × 5 squares of 45 mm, 34 mm markers, DICT_4X4_50) spans 315 × 225 mm:
large enough that the fixed camera, about 0.8 m away, sees ~35 px squares, small enough for the
arm camera at 0.3–0.45 m to see most of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from localisation.types import Intrinsics


class BoardNotFound(RuntimeError):
    """Too few of the board's corners were seen to give a trustworthy pose."""


@dataclass(frozen=True)
class BoardSpec:
    squares_x: int = 7
    squares_y: int = 5
    square: float = 0.045  # m
    marker: float = 0.034  # m
    dictionary: int = cv2.aruco.DICT_4X4_50

    @property
    def size(self) -> tuple[float, float]:
        """Outer width and height, metres."""
        return self.squares_x * self.square, self.squares_y * self.square

    def board(self) -> cv2.aruco.CharucoBoard:
        d = cv2.aruco.getPredefinedDictionary(self.dictionary)
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square, self.marker, d)

    def corners(self) -> np.ndarray:
        """The inner corners in the board frame, (M, 3) metres, indexed by ChArUco id."""
        return np.asarray(self.board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def image(self, px_per_square: int = 160) -> np.ndarray:
        """The printable board, greyscale uint8, the full board with no margin."""
        w, h = self.squares_x * px_per_square, self.squares_y * px_per_square
        return self.board().generateImage((w, h), marginSize=0, borderBits=1)


DEFAULT_BOARD = BoardSpec()


@dataclass(frozen=True)
class BoardView:
    """The board as one camera saw it."""

    ids: np.ndarray  # (K,) ChArUco corner ids
    pixels: np.ndarray  # (K, 2) sub-pixel corner positions
    T_cam_board: np.ndarray  # 4×4
    rms_px: float  # reprojection error of the pose

    @property
    def count(self) -> int:
        return len(self.ids)


MIN_CORNERS = 8


def detect_board(
    color: np.ndarray,
    intrinsics: Intrinsics,
    spec: BoardSpec = DEFAULT_BOARD,
    *,
    min_corners: int = MIN_CORNERS,
) -> BoardView:
    """Find the board's corners in an RGB image and its pose in the camera frame.

    Raises :class:`BoardNotFound` when fewer than ``min_corners`` corners are seen (the pose of
    a board seen by a handful of corners is too weak to calibrate with)."""
    if min_corners < 4:
        raise ValueError("a board pose needs at least 4 corners")
    grey = cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2GRAY)
    detector = cv2.aruco.CharucoDetector(spec.board())
    pixels, ids, _, marker_ids = detector.detectBoard(grey)
    n = 0 if ids is None else len(ids)
    if n < min_corners:
        markers = 0 if marker_ids is None else len(marker_ids)
        raise BoardNotFound(
            f"board not found: {n} corners seen ({markers} markers), at least {min_corners} "
            "needed; is the board in view, lit and not too far or too oblique?"
        )
    ids = ids.reshape(-1).astype(int)
    pixels = pixels.reshape(-1, 2).astype(np.float64)
    T, rms = board_pose(spec.corners()[ids], pixels, intrinsics)
    return BoardView(ids, pixels, T, rms)


def camera_matrix(intr: Intrinsics) -> np.ndarray:
    return np.array([[intr.fx, 0, intr.cx], [0, intr.fy, intr.cy], [0, 0, 1.0]])


def board_pose(
    object_points: np.ndarray, pixels: np.ndarray, intr: Intrinsics
) -> tuple[np.ndarray, float]:
    """``T_cam_obj`` from 3-D points and their pixels (IPPE for points on a z = 0 plane, SQPnP
    for any others, then LM refinement); returns it with the RMS reprojection error in pixels.
    Images are undistorted (the D415 colour stream is rectified): no distortion coefficients."""
    K, dist = camera_matrix(intr), np.zeros(5)
    obj = np.ascontiguousarray(object_points, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    planar = np.abs(object_points[:, 2]).max() < 1e-9
    flag = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=flag)
    if not ok:
        raise BoardNotFound("solvePnP found no pose for the board's corners")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - pixels) ** 2, axis=1))))
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T, rms


def board_facing(
    centre: np.ndarray, viewer: np.ndarray, spec: BoardSpec = DEFAULT_BOARD
) -> np.ndarray:
    """``T_base_board`` of a board centred at ``centre`` whose printed face looks at ``viewer``
    upright (rows horizontal); e.g. where to put it for a camera at ``viewer``."""
    from localisation import geometry as g

    T = g.look_at(np.asarray(viewer, float), np.asarray(centre, float))
    w, h = spec.size
    T[:3, 3] = np.asarray(centre, float) - T[:3, :3] @ np.array([w / 2, h / 2, 0.0])
    return T
