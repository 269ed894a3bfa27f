"""The cell the settings ask for: the simulated rig (started here when none runs), a real FR3
with two RealSense cameras, or none.

Everything opened is entered on the caller's :class:`contextlib.ExitStack`, so closing the
stack disconnects the cell and stops a rig process this service started.
"""

from __future__ import annotations

import contextlib
import logging

from robot.rig import SimRig, sim_rig

from .calibration_file import CalibrationInfo, latest_calibration
from .cell import Calibration, Cell
from .settings import Settings

log = logging.getLogger(__name__)


class CellUnavailable(RuntimeError):
    """The cell cannot be opened as configured; the message says what to change."""


def open_cell(
    settings: Settings, stack: contextlib.ExitStack
) -> tuple[SimRig | None, Cell | None, CalibrationInfo | None]:
    """Open the configured cell on ``stack``: ``(rig or None, cell or None, calibration)``."""
    if settings.rig == "none":
        log.info("no cell (PICKPOINT_RIG=none): localisation, history and models only")
        return None, None, None
    info = latest_calibration(settings.calibration_dir)
    if settings.rig == "sim":
        log_dir = settings.log_dir
        log_dir.mkdir(parents=True, exist_ok=True)
        rig = stack.enter_context(
            sim_rig(
                settings.scenario,
                settings.seed,
                host=settings.rig_host,
                port=settings.rig_port,
                log_file=log_dir / "rig.log",
            )
        )
        if info is None:
            T_fix, T_eih = rig.nominal_extrinsics
            info = CalibrationInfo(Calibration(T_fix, T_eih, "scenario nominal (uncalibrated)"))
        cell = Cell.simulated(rig, info.calibration)
        where = "started here" if rig.started_here else "already running"
        log.info("simulated rig %s (%s), scenario %r", rig.robot_host, where, rig.scenario.name)
    else:
        rig = None
        if info is None:
            raise CellUnavailable(
                f"rig 'real' needs a calibration: no *.json in {settings.calibration_dir} "
                "(PICKPOINT_CALIBRATION_DIR); calibrate the cell first"
            )
        cell = real_cell(settings, info.calibration)
    stack.enter_context(cell)
    return rig, cell, info


def real_cell(settings: Settings, calibration: Calibration) -> Cell:
    """An FR3 at ``robot_ip`` with RealSense cameras by serial (needs the ``realsense`` extra)."""
    from robot.arm import FrankyArm
    from robot.cameras import EyeInHandMount, FixedMount, make_camera
    from robot.gripper import FrankyGripper
    from robot.kinematics import FR3Kinematics

    arm = FrankyArm(settings.robot_ip, enforce_realtime=True)
    gripper = FrankyGripper(settings.robot_ip)
    eih_mount = EyeInHandMount(lambda: arm.state().q, FR3Kinematics(), calibration.T_flange_eih)
    cameras = {
        "fix": make_camera(
            "realsense",
            name="fixed",
            serial=settings.realsense_fixed_serial,
            mount=FixedMount(calibration.T_base_fix),
        ),
        "eih": make_camera(
            "realsense", name="eih", serial=settings.realsense_eih_serial, mount=eih_mount
        ),
    }
    return Cell(arm, gripper, cameras, calibration)
