"""``pickpoint calibrate eye-in-hand|fixed``: calibrate a camera on the (simulated) cell."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from app.commands.recording_args import add_record_arg, recording
from app.commands.sim import add_rig_args, add_scenario_args

log = logging.getLogger(__name__)

DEFAULT_DIR = Path("data/calibration")  # where the service looks (PICKPOINT_CALIBRATION_DIR)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="hand-eye calibration of the arm camera, or the fixed camera's extrinsics",
        description="eye-in-hand: the arm views a ChArUco board from --poses poses and "
        "T_flange_eih is solved by all five OpenCV hand-eye methods (the best by residual is "
        "kept). fixed: the board is placed --placements times; the calibrated arm camera "
        "locates it and T_base_fix is solved by PnP. Uses a running rig or starts one.",
    )
    p.add_argument("target", choices=["eye-in-hand", "fixed"], help="which camera")
    add_scenario_args(p)
    p.add_argument(
        "--poses", type=int, default=20, help="eye-in-hand: arm poses (default 20, min 3)"
    )
    p.add_argument("--placements", type=int, default=5, help="fixed: board placements (1–8)")
    p.add_argument("--views", type=int, default=4, help="fixed: arm-camera views per placement")
    p.add_argument(
        "--eih",
        type=Path,
        help=f"fixed: the eye-in-hand calibration to use (default: newest in {DEFAULT_DIR}/)",
    )
    p.add_argument("--out", type=Path, required=True, help="calibration file to write (JSON)")
    add_rig_args(p)
    add_record_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.experiments.calibration import run_eye_in_hand, run_fixed
    from robot.calibration.handeye import CalibrationError
    from robot.calibration.record import CalibrationFileError, latest_records, load_record
    from robot.safety.limits import LimitError
    from robot.sim.process import sim_rig
    from robot.sim.scenario import ScenarioError

    if args.poses < 3:
        print("pickpoint calibrate: --poses must be at least 3 (hand-eye needs 3 rotations)")
        return 2
    if args.views < 2:
        print("pickpoint calibrate: --views must be at least 2")
        return 2
    eih = None
    if args.target == "fixed":
        try:
            eih = (
                load_record(args.eih)
                if args.eih
                else latest_records(DEFAULT_DIR).get("eye_in_hand")
            )
        except CalibrationFileError as e:
            print(f"pickpoint calibrate: {e}")
            return 2
        if eih is None or eih.kind != "eye_in_hand":
            print(
                "pickpoint calibrate: the fixed camera is calibrated through the arm camera; "
                "run `pickpoint calibrate eye-in-hand` first or pass --eih FILE"
            )
            return 2

    with recording(args, f"calibrate-{args.target}") as rec:

        def progress(msg: str) -> None:
            print(f"calibrate: {msg}", flush=True)
            rec.text(f"calibrate: {msg}")

        try:
            with sim_rig(args.scenario, seed=args.seed, host=args.host, port=args.port) as rig:
                if args.target == "eye-in-hand":
                    record, truth = run_eye_in_hand(rig, poses=args.poses, progress=progress)
                else:
                    record, truth = run_fixed(
                        rig, eih, placements=args.placements, views=args.views, progress=progress
                    )
        except (ScenarioError, CalibrationError, LimitError) as e:  # LimitError: a move refused
            print(f"pickpoint calibrate: {e}")
            return 2
    path = record.save(args.out)
    r = record.residuals
    print(f"calibrate: {record.transform_name} by {record.method} written to {path}")
    if record.kind == "eye_in_hand":
        print(
            f"calibrate: board residual {r['translation_mm_rms']:.3f} mm / "
            f"{r['rotation_deg_rms']:.4f}° RMS over {len(record.poses)} poses"
        )
        for name, m in record.details["methods"].items():
            mr = m["residuals"]
            print(
                f"  {name:<11} residual {mr['translation_mm_rms']:.3f} mm "
                f"{mr['rotation_deg_rms']:.4f}°"
            )
    else:
        print(
            f"calibrate: reprojection {r['reprojection_px_rms']:.3f} px RMS, "
            f"{r['points']} corners from {r['placements']} placements"
        )
    print(
        f"calibrate: against the simulator's truth: {truth.rotation_deg:.4f}°, "
        f"{truth.translation_mm:.3f} mm"
    )
    return 0
