"""The cell the settings ask for: the simulated rig (started here when none runs), a real FR3
with two RealSense cameras, or none; and the :class:`CellSite`, what the service knows of where
that cell stands (the runtime asks it, never whether the cell is simulated).

Everything opened is entered on the caller's :class:`contextlib.ExitStack`, so closing the
stack disconnects the cell and stops a rig process this service started.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.harvest.config import HarvestConfig
from app.harvest.layout import CellLayout
from app.service.settings import Settings
from localisation.observation import DEFAULT_RADIUS
from robot.arm.config import FrankyArmConfig
from robot.calibration.record import assemble, latest_records
from robot.cameras.configs import RealSenseCameraConfig
from robot.cell import Calibration, Cell, CellConfig
from robot.gripper.config import FrankyGripperConfig
from robot.kinematics import Q_HOME
from robot.safety.keepout import Cylinder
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


@dataclass(frozen=True)
class CellSite:
    """Where the cell stands: from the scenario on the simulated rig, from the settings on a
    real cell (settings override the scenario where they give a value).

    Attributes:
        scenario, seed: the simulated world (None on a real cell), for the session's record.
        radius: the fruit's nominal radius, m.
        largest_radius: the variety's largest fruit's largest semi-axis, m (None: the
            harvest's default width limit).
        layout: the bin and the keep-out zones; None when there is no bin (harvest jobs off).
        home_q: where ``POST /home`` goes.
        truth: the simulator's motion-capture fruit (evaluation only); None on a real cell.
        process: the rig process this service started, to watch; None otherwise.
    """

    scenario: str | None = None
    seed: int | None = None
    radius: float = DEFAULT_RADIUS
    largest_radius: float | None = None
    layout: CellLayout | None = None
    home_q: np.ndarray = field(default_factory=Q_HOME.copy)
    truth: Callable[[], list[dict]] | None = None
    process: subprocess.Popen | None = None

    @property
    def harvest_config(self) -> HarvestConfig:
        """The harvest loop's settings for this site's variety."""
        return HarvestConfig.for_variety(self.radius, self.largest_radius)

    @classmethod
    def of(cls, settings: Settings, rig: SimRig | None = None) -> CellSite:
        """The site of ``rig`` (the simulated cell), or of a real cell from ``settings``."""
        s = settings
        home = None if s.home_q is None else np.array(s.home_q, dtype=np.float64)
        if rig is None:
            return cls(
                radius=DEFAULT_RADIUS if s.fruit_radius is None else s.fruit_radius,
                largest_radius=s.fruit_radius_max,
                layout=_settings_layout(s),
                home_q=Q_HOME.copy() if home is None else home,
            )
        from robot.sim.client import Mocap, RigChannel

        sc = rig.scenario
        # Q_HOME drives the hand into a branch of the default scenario: its start is clear
        start = np.array(sc.robot.initial_q, dtype=np.float64)
        mocap = Mocap(RigChannel(rig.channel.host, rig.channel.port, timeout=2.0))
        return cls(
            scenario=sc.name,
            seed=sc.seed,
            radius=sc.nominal_radius if s.fruit_radius is None else s.fruit_radius,
            largest_radius=sc.largest_radius if s.fruit_radius_max is None else s.fruit_radius_max,
            layout=CellLayout.from_scenario(sc),
            home_q=start if home is None else home,
            truth=mocap.fruits,
            process=rig.process,
        )


def _settings_layout(s: Settings) -> CellLayout | None:
    if s.bin_position is None:
        return None
    zones = tuple(
        Cylinder(f"keep-out {i}", x, y, r, 0.0, h) for i, (x, y, r, h) in enumerate(s.keep_out)
    )
    return CellLayout(np.array(s.bin_position, float), s.bin_top, zones)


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
        cell = Cell.from_config(real_cell_config(settings), info.calibration)
    stack.enter_context(cell)
    return rig, cell, info


def real_cell_config(settings: Settings) -> CellConfig:
    """An FR3 at ``robot_ip`` with RealSense cameras by serial (needs the ``realsense`` extra),
    checked before anything connects."""
    return CellConfig(
        arm=FrankyArmConfig(settings.robot_ip, enforce_realtime=True),
        gripper=FrankyGripperConfig(settings.robot_ip),
        cameras={
            "fix": RealSenseCameraConfig("fixed", serial=settings.realsense_fixed_serial),
            "eih": RealSenseCameraConfig("eih", serial=settings.realsense_eih_serial),
        },
    )
