"""The cell the settings ask for: the simulated rig (started here when none runs), a real FR3
with two RealSense cameras, or none.

Everything opened is entered on the caller's :class:`contextlib.ExitStack`, so closing the
stack disconnects the cell and stops a rig process this service started.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
from dataclasses import dataclass, field
from pathlib import Path

from app.service.settings import Settings
from robot.calibration.record import assemble, latest_records
from robot.cell import Calibration, Cell
from robot.sim.process import SimRig, sim_rig

log = logging.getLogger(__name__)


class CellUnavailable(RuntimeError):
    """The cell cannot be opened as configured; the message says what to change."""


@dataclass(frozen=True)
class CalibrationInfo:
    """The calibration the runtime uses, with when it was made (None: nominal) and the files."""

    calibration: Calibration
    calibrated_at: dt.datetime | None = None
    paths: tuple[Path, ...] = ()
    meta: dict = field(default_factory=dict)


def load_calibration_info(folder: Path, nominal: Calibration | None) -> CalibrationInfo:
    """The newest eye-in-hand and fixed calibrations in ``folder`` (``pickpoint calibrate``
    writes them); ``nominal`` stands in for a missing one (a real cell has no nominal: both are
    required)."""
    records = latest_records(folder)
    if nominal is None:
        missing = {"eye_in_hand", "fixed"} - set(records)
        if missing:
            raise CellUnavailable(
                f"rig 'real' needs both calibrations; none of kind {sorted(missing)} in "
                f"{folder} (PICKPOINT_CALIBRATION_DIR): run `pickpoint calibrate` first"
            )
        nominal = Calibration(records["fixed"].T, records["eye_in_hand"].T, "calibrated")
    cal = assemble(nominal, records.get("eye_in_hand"), records.get("fixed"))
    when = max((dt.datetime.fromisoformat(r.created) for r in records.values()), default=None)
    log.info("calibration in use: %s", cal.source)
    meta = {k: {"method": r.method, "residuals": r.residuals} for k, r in records.items()}
    return CalibrationInfo(cal, when, tuple(r.path for r in records.values() if r.path), meta)


def open_cell(
    settings: Settings, stack: contextlib.ExitStack
) -> tuple[SimRig | None, Cell | None, CalibrationInfo | None]:
    """Open the configured cell on ``stack``: ``(rig or None, cell or None, calibration)``."""
    if settings.rig == "none":
        log.info("no cell (PICKPOINT_RIG=none): localisation, history and models only")
        return None, None, None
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
        info = load_calibration_info(settings.calibration_dir, rig.nominal_calibration())
        cell = Cell.simulated(rig, info.calibration)
        where = "started here" if rig.started_here else "already running"
        log.info("simulated rig %s (%s), scenario %r", rig.robot_host, where, rig.scenario.name)
    else:
        rig = None
        info = load_calibration_info(settings.calibration_dir, None)
        cell = real_cell(settings, info.calibration)
    stack.enter_context(cell)
    return rig, cell, info


def real_cell(settings: Settings, calibration: Calibration) -> Cell:
    """An FR3 at ``robot_ip`` with RealSense cameras by serial (needs the ``realsense`` extra)."""
    from robot.arm import FrankyArm
    from robot.cameras import EyeInHandMount, FixedMount, make_camera
    from robot.gripper import FrankyGripper
    from robot.kinematics import FR3Kinematics
    from robot.safety.estop import StopLatch

    latch = StopLatch()
    arm = FrankyArm(settings.robot_ip, enforce_realtime=True, latch=latch)
    gripper = FrankyGripper(settings.robot_ip, latch=latch)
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
