"""Calibration runs on the simulated cell: place the board as an operator would, run the
routine of :mod:`robot.calibration.routine`, store the record.

The rig places the board (``place_board``) where a person would put it: in front of the tree,
facing the arm for the hand-eye run, facing the fixed camera (at the scenario's *nominal* mount,
which is what a person knows) for the fixed run. The routines see only camera images; the
simulator's true mounting is read afterwards, to report the calibration's error, and stored
beside the result as evaluation.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.harvest.layout import CellLayout
from localisation import geometry as g
from robot.calibration.board import DEFAULT_BOARD, board_facing
from robot.calibration.handeye import CalibrationError
from robot.calibration.record import CalibrationRecord, assemble
from robot.calibration.routine import (
    DEFAULT_POSES,
    calibrate_eye_in_hand,
    calibrate_fixed,
)
from robot.cell import Cell
from robot.safety.guarded import GuardedArm
from robot.sim.client import Mocap
from robot.sim.process import SimRig

log = logging.getLogger(__name__)

# Where the board goes for the hand-eye run: in front of the tree, facing the arm's workspace.
EIH_BOARD_CENTRE = np.array([0.42, 0.0, 0.62])
EIH_BOARD_FACING = np.array([0.0, 0.0, 0.85])
# For the fixed camera: spread over its view of the space before the tree, near and far.
FIXED_BOARD_CENTRES = (
    (0.38, 0.00, 0.70),
    (0.36, -0.20, 0.56),
    (0.36, 0.20, 0.56),
    (0.42, -0.18, 0.86),
    (0.42, 0.18, 0.86),
    (0.30, 0.00, 0.92),
    (0.44, 0.00, 0.48),
    (0.32, -0.12, 0.78),
)
FIXED_TILT_DEG = 15.0  # random tilt of each placement away from facing the camera squarely


@dataclass(frozen=True)
class TruthError:
    rotation_deg: float
    translation_mm: float

    def as_dict(self) -> dict[str, float]:
        return dict(vars(self))


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> TruthError:
    return TruthError(
        float(np.degrees(g.rotation_error(T_est[:3, :3], T_true[:3, :3]))),
        float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) * 1e3),
    )


def fixed_board_poses(viewer: np.ndarray, count: int, seed: int = 0) -> list[np.ndarray]:
    """Board poses for the fixed run: facing ``viewer``, each tilted up to FIXED_TILT_DEG."""
    if not 1 <= count <= len(FIXED_BOARD_CENTRES):
        raise CalibrationError(f"placements must be 1–{len(FIXED_BOARD_CENTRES)}, got {count}")
    rng = np.random.default_rng(seed)
    out = []
    for c in FIXED_BOARD_CENTRES[:count]:
        T = board_facing(np.array(c), viewer)
        axis = rng.normal(size=3)
        tilt = g.rotvec_to_matrix(axis / np.linalg.norm(axis) * np.radians(FIXED_TILT_DEG))
        centre = np.array(c)
        R = tilt @ T[:3, :3]
        w, h = DEFAULT_BOARD.size
        out.append(g.make_transform(R, centre - R @ np.array([w / 2, h / 2, 0.0])))
    return out


def run_eye_in_hand(
    rig: SimRig,
    *,
    poses: int = DEFAULT_POSES,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> tuple[CalibrationRecord, TruthError]:
    """Hand-eye calibration on the simulated cell."""
    nominal = rig.nominal_calibration()
    rig.channel.place_board(board_facing(EIH_BOARD_CENTRE, EIH_BOARD_FACING))
    try:
        with Cell.simulated(rig, nominal) as cell:
            arm = CellLayout.from_scenario(rig.scenario).guard(cell.arm)
            _view_board(cell, arm, EIH_BOARD_CENTRE)
            result, samples = calibrate_eye_in_hand(
                arm,
                cell.cameras["eih"],
                cell.kinematics,
                nominal.T_flange_eih,
                poses=poses,
                seed=seed,
                progress=progress,
            )
    finally:
        rig.channel.place_board(None)
    T_true = Mocap(rig.channel).true_extrinsics()[1]  # evaluation only, after the fact
    truth = transform_error(result.best.T_flange_cam, T_true)
    record = CalibrationRecord(
        kind="eye_in_hand",
        T=result.best.T_flange_cam,
        method=result.best.method,
        residuals=result.best.residuals.as_dict(),
        poses=[s.as_json() for s in samples],
        details={
            "methods": {
                n: {
                    "T": s.T_flange_cam.tolist(),
                    "residuals": s.residuals.as_dict(),
                    "truth_error": transform_error(s.T_flange_cam, T_true).as_dict(),
                }
                for n, s in result.solutions.items()
            },
            "poses_planned": poses,
            "board": _board_json(),
            "rig": _rig_json(rig),
            "truth_error": truth.as_dict(),
        },
    )
    return record, truth


def run_fixed(
    rig: SimRig,
    eye_in_hand: CalibrationRecord,
    *,
    placements: int = 5,
    views: int = 4,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> tuple[CalibrationRecord, TruthError]:
    """The fixed camera's extrinsics on the simulated cell, with ``eye_in_hand`` calibrated."""
    nominal = rig.nominal_calibration()
    cal = assemble(nominal, eye_in_hand=eye_in_hand)
    boards = fixed_board_poses(nominal.T_base_fix[:3, 3], placements, seed)
    try:
        with Cell.simulated(rig, cal) as cell:
            sol, done = calibrate_fixed(
                CellLayout.from_scenario(rig.scenario).guard(cell.arm),
                cell.cameras["eih"],
                cell.cameras["fix"],
                cell.kinematics,
                cal.T_flange_eih,
                nominal.T_base_fix,
                [lambda T=T: rig.channel.place_board(T) for T in boards],
                views=views,
                seed=seed,
                progress=progress,
            )
    finally:
        rig.channel.place_board(None)
    truth = transform_error(sol.T_base_cam, Mocap(rig.channel).true_extrinsics()[0])
    record = CalibrationRecord(
        kind="fixed",
        T=sol.T_base_cam,
        method="pnp-eye-in-hand-board",
        residuals={
            "reprojection_px_rms": sol.rms_px,
            "reprojection_px_max": sol.max_px,
            "points": sol.points,
            "placements": sol.placements,
        },
        poses=[
            {
                "T_base_board": p.T_base_board.tolist(),
                "eih_spread": p.spread.as_dict(),
                "fixed_corners": len(p.ids),
                "eih_views": [s.as_json() for s in p.samples],
            }
            for p in done
        ],
        details={
            "eye_in_hand": str(eye_in_hand.path or eye_in_hand.created),
            "board": _board_json(),
            "rig": _rig_json(rig),
            "truth_error": truth.as_dict(),
        },
    )
    return record, truth


def _view_board(cell: Cell, arm: GuardedArm, centre: np.ndarray) -> None:
    """Bring the arm camera to look at where the board was put (the operator's hint)."""
    from robot.planning.viewpoints import plan_viewpoint

    vp = plan_viewpoint(
        cell.kinematics,
        centre,
        cell.calibration.T_flange_eih,
        arm.state().q,
        distance=0.4,
        elevations=(20.0, 10.0, 30.0),
        rolls=(0.0, 90.0, -90.0),
    )
    arm.move_joints(vp.q)


def _board_json() -> dict:
    b = DEFAULT_BOARD
    return {
        "type": "charuco",
        "squares": [b.squares_x, b.squares_y],
        "square_m": b.square,
        "marker_m": b.marker,
        "dictionary": "DICT_4X4_50",
    }


def _rig_json(rig: SimRig) -> dict:
    return {"kind": "sim", "scenario": rig.scenario.name, "seed": rig.scenario.seed}
