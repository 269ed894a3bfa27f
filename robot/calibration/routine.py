"""The calibration routines on a cell: move the arm, look at the board, solve.

:func:`board_views` plans eye-in-hand camera poses around a board: on a cap about the board's
normal (tilts 10–35°, all azimuths, rolls ±40° about the optical axis, 0.30–0.45 m away), so the
flange rotates about many axes, which is what hand-eye calibration needs. Every pose passes the
workspace check and IK before the arm is asked to go there, and the arm itself checks again.

:func:`calibrate_eye_in_hand` collects (flange, board) pairs at those poses and solves
``T_flange_eih`` by all five methods; :func:`calibrate_fixed` puts the board's corners into the
base frame with the calibrated eye-in-hand camera and solves the fixed camera's pose by PnP.
Neither reads the simulator's truth: the board's placement comes from what the cameras see.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from localisation import geometry as g
from robot.arm.base import Arm
from robot.calibration.board import DEFAULT_BOARD, BoardNotFound, BoardSpec, BoardView, detect_board
from robot.calibration.fixed import FixedSolution, solve_fixed
from robot.calibration.handeye import (
    CalibrationError,
    HandEyeResult,
    Residuals,
    board_residuals,
    solve_hand_eye,
)
from robot.cameras.base import Camera
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.safety import limits

log = logging.getLogger(__name__)

DEFAULT_POSES = 20
MIN_TCP_CLEARANCE = 0.08  # m the TCP stays on the viewer's side of the board plane
MAX_JOINT_STEP = 1.2  # rad: no joint turns further than this between consecutive views
Progress = Callable[[str], None]


@dataclass(frozen=True)
class BoardSample:
    q: np.ndarray
    T_base_flange: np.ndarray
    view: BoardView

    def as_json(self) -> dict:
        return {
            "q": self.q.tolist(),
            "T_base_flange": self.T_base_flange.tolist(),
            "T_cam_board": self.view.T_cam_board.tolist(),
            "corners": self.view.count,
            "rms_px": self.view.rms_px,
        }


def board_views(
    kin: FR3Kinematics,
    T_base_board: np.ndarray,
    T_flange_cam: np.ndarray,
    q_start: np.ndarray,
    n: int,
    *,
    spec: BoardSpec = DEFAULT_BOARD,
    seed: int = 0,
    workspace: limits.Workspace | None = None,
    tilt_deg: tuple[float, float] = (10.0, 35.0),
    distance: tuple[float, float] = (0.30, 0.45),
    max_tries: int = 30,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to ``n`` reachable ``(q, T_base_tcp)`` poses that look at the board, in an order that
    keeps each motion short. ``T_base_board`` may be rough (a few cm, a few degrees)."""
    workspace = workspace or limits.Workspace()
    rng = np.random.default_rng(seed)
    R_b = T_base_board[:3, :3]
    w, h = spec.size
    centre = g.transform_points(T_base_board, np.array([w / 2, h / 2, 0.0]))
    normal, e1, e2 = -R_b[:, 2], R_b[:, 0], R_b[:, 1]  # normal: towards the viewer
    T_cam_tcp = g.invert(T_flange_cam) @ kin.T_flange_tcp
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    q_prev = np.asarray(q_start, dtype=np.float64)
    golden = np.pi * (3 - np.sqrt(5))
    for k in range(n * max_tries):
        if len(poses) == n:
            break
        tilt = np.radians(rng.uniform(*tilt_deg))
        azim = k * golden + rng.uniform(-0.3, 0.3)
        d = rng.uniform(*distance)
        eye = centre + d * (
            np.cos(tilt) * normal + np.sin(tilt) * (np.cos(azim) * e1 + np.sin(azim) * e2)
        )
        target = centre + rng.uniform(-0.03, 0.03) * e1 + rng.uniform(-0.03, 0.03) * e2
        z = target - eye
        z /= np.linalg.norm(z)
        x = e1 - (e1 @ z) * z
        x /= np.linalg.norm(x)
        R_cam = np.column_stack([x, np.cross(z, x), z]) @ g.rot_z(np.radians(rng.uniform(-40, 40)))
        T_tcp = g.make_transform(R_cam, eye) @ T_cam_tcp
        if normal @ (T_tcp[:3, 3] - centre) < MIN_TCP_CLEARANCE:
            continue
        try:
            workspace.check(T_tcp, kin.T_flange_tcp)
        except limits.LimitError:
            continue
        ik = kin.ik(T_tcp, q_prev, max_restarts=2)
        if not ik.success or np.abs(ik.q - q_prev).max() > MAX_JOINT_STEP:
            continue  # unreachable, or a far IK branch whose joint motion would sweep wide
        poses.append((ik.q, T_tcp))
        q_prev = ik.q
    if not poses:
        raise CalibrationError(
            f"no reachable pose looks at the board near {np.round(centre, 3).tolist()} m; "
            "move the board closer to the arm"
        )
    return poses


class NotSettled(RuntimeError):
    """The arm kept moving: an image and a joint reading would not belong together."""


def _look(arm: Arm, camera: Camera, kin: FR3Kinematics, spec: BoardSpec) -> BoardSample:
    if not (arm.wait_settled() or arm.wait_settled(timeout=5.0)):
        raise NotSettled("the arm did not come to rest; pose skipped")
    frame = camera.read_fresh(timeout=5.0)  # exposed at rest, as the joints read below are
    q = arm.state().q
    view = detect_board(frame.color, frame.intrinsics, spec)
    return BoardSample(q, kin.fk(q, "flange"), view)


def collect_board_samples(
    arm: Arm,
    camera: Camera,
    kin: FR3Kinematics,
    poses: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    spec: BoardSpec = DEFAULT_BOARD,
    progress: Progress | None = None,
) -> list[BoardSample]:
    """Visit ``poses`` with the arm and detect the board from each (poses where the board is
    not found are logged and skipped)."""
    samples = []
    for i, (q, T_tcp) in enumerate(poses):
        arm.move_to_pose(T_tcp, q_hint=q)
        try:
            s = _look(arm, camera, kin, spec)
        except (BoardNotFound, NotSettled) as e:
            log.warning("pose %d/%d: %s", i + 1, len(poses), e)
            continue
        samples.append(s)
        if progress:
            progress(f"pose {i + 1}/{len(poses)}: {s.view.count} corners, {s.view.rms_px:.2f} px")
    return samples


def locate_board(
    arm: Arm,
    camera: Camera,
    kin: FR3Kinematics,
    T_flange_cam: np.ndarray,
    spec: BoardSpec = DEFAULT_BOARD,
) -> np.ndarray:
    """The board's pose in the base frame from the eye-in-hand camera where the arm is now."""
    s = _look(arm, camera, kin, spec)
    return s.T_base_flange @ T_flange_cam @ s.view.T_cam_board


def calibrate_eye_in_hand(
    arm: Arm,
    camera: Camera,
    kin: FR3Kinematics,
    T_flange_cam_nominal: np.ndarray,
    *,
    poses: int = DEFAULT_POSES,
    spec: BoardSpec = DEFAULT_BOARD,
    seed: int = 0,
    progress: Progress | None = None,
) -> tuple[HandEyeResult, list[BoardSample]]:
    """Hand-eye calibration with the board in view of the eye-in-hand camera now.

    The nominal transform only plans the views (a few mm off is fine); the result does not
    depend on it."""
    if poses < 3:
        raise CalibrationError(f"hand-eye calibration needs at least 3 poses, got {poses}")
    T_board = locate_board(arm, camera, kin, T_flange_cam_nominal, spec)
    plan = board_views(
        kin, T_board, T_flange_cam_nominal, arm.state().q, poses, spec=spec, seed=seed
    )
    samples = collect_board_samples(arm, camera, kin, plan, spec=spec, progress=progress)
    if len(samples) < max(3, poses // 2):
        raise CalibrationError(
            f"the board was found from only {len(samples)} of {len(plan)} poses; "
            "check that it is in view and lit"
        )
    result = solve_hand_eye(
        [s.T_base_flange for s in samples], [s.view.T_cam_board for s in samples]
    )
    return result, samples


@dataclass(frozen=True)
class FixedPlacement:
    """One board placement as both cameras saw it."""

    T_base_board: np.ndarray  # from the eye-in-hand views
    spread: Residuals  # how well those views agreed
    ids: np.ndarray  # corners the fixed camera saw
    pixels: np.ndarray  # their mean pixels over the fixed camera's frames
    samples: list[BoardSample]


def _fixed_view(
    camera: Camera, spec: BoardSpec, frames: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corner ids seen in every one of ``frames`` fixed-camera frames, their mean pixels (the
    board is still: averaging removes sensor noise), and one frame's board pose."""
    views = []
    camera.read_fresh(timeout=5.0)  # the board has been placed
    for _ in range(frames):
        f = camera.read(timeout=5.0)
        views.append(detect_board(f.color, f.intrinsics, spec))
    ids = set(views[0].ids.tolist())
    for v in views[1:]:
        ids &= set(v.ids.tolist())
    ids = np.array(sorted(ids), dtype=int)
    px = np.mean([v.pixels[np.searchsorted(v.ids, ids)] for v in views], axis=0)
    return ids, px, views[0].T_cam_board


def calibrate_fixed(
    arm: Arm,
    eih_camera: Camera,
    fixed_camera: Camera,
    kin: FR3Kinematics,
    T_flange_eih: np.ndarray,
    T_base_fix_nominal: np.ndarray,
    placements: Sequence[Callable[[], None]],
    *,
    views: int = 4,
    frames: int = 5,
    spec: BoardSpec = DEFAULT_BOARD,
    seed: int = 0,
    progress: Progress | None = None,
) -> tuple[FixedSolution, list[FixedPlacement]]:
    """The fixed camera's pose. ``placements`` are callables that each put the board somewhere
    in the fixed camera's view (on the simulated rig the rig places it; on a real cell they ask
    the operator); ``T_flange_eih`` must be calibrated, since its error carries into the
    result; the nominal fixed pose only aims the arm camera at the board."""
    done: list[FixedPlacement] = []
    for k, place in enumerate(placements):
        place()
        arm.move_joints(Q_PARK)
        arm.wait_settled()
        try:
            ids, px, T_fix_board = _fixed_view(fixed_camera, spec, frames)
        except BoardNotFound as e:
            log.warning("placement %d: the fixed camera does not see the board: %s", k + 1, e)
            continue
        T_rough = T_base_fix_nominal @ T_fix_board
        plan = board_views(
            kin, T_rough, T_flange_eih, arm.state().q, views, spec=spec, seed=seed + k
        )
        samples = collect_board_samples(arm, eih_camera, kin, plan, spec=spec)
        if len(samples) < 2:
            log.warning("placement %d: the arm camera saw the board from < 2 poses", k + 1)
            continue
        T_board, spread = board_residuals(
            np.array([s.T_base_flange @ T_flange_eih @ s.view.T_cam_board for s in samples])
        )
        done.append(FixedPlacement(T_board, spread, ids, px, samples))
        if progress:
            progress(
                f"placement {k + 1}/{len(placements)}: fixed camera {len(ids)} corners, arm "
                f"camera {len(samples)} views agreeing to {spread.translation_mm_rms:.2f} mm"
            )
    if not done:
        raise CalibrationError("the board was not seen by both cameras at any placement")
    corners = spec.corners()
    points = np.vstack([g.transform_points(p.T_base_board, corners[p.ids]) for p in done])
    pixels = np.vstack([p.pixels for p in done])
    return solve_fixed(points, pixels, fixed_camera.intrinsics, len(done)), done
