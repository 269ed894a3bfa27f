"""The cell as the software drives it: arm, hand, both cameras on their calibrated mounts.

The same object serves the simulated rig and a real cell; only the backends differ, each made
from its validated configuration (:class:`CellConfig`: the arm's, the hand's, the cameras'). Cameras
are stamped from the calibration (the fixed camera's extrinsics, FK + hand-eye for the
eye-in-hand camera), never from simulator truth.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from localisation.types import CAMERA_KEYS, RIG_CAMERA, CameraKey, RGBDFrame
from robot.arm.config import FrankyArmConfig, make_arm
from robot.arm.franky import FrankyArm
from robot.calibration.record import Calibration
from robot.cameras import (
    Camera,
    CameraConfig,
    EyeInHandMount,
    FixedMount,
    Mount,
    SimCameraConfig,
    make_camera,
)
from robot.gripper.base import GripperError
from robot.gripper.config import FrankyGripperConfig, make_gripper
from robot.gripper.franky import FrankyGripper
from robot.kinematics import FR3Kinematics
from robot.safety.estop import StopLatch

if TYPE_CHECKING:
    from robot.sim.process import SimRig

log = logging.getLogger(__name__)


__all__ = ["Calibration", "Cell", "CellConfig"]


@dataclass(frozen=True)
class CellConfig:
    """What a cell is made of: the arm, the hand and both cameras, each a validated config
    (:mod:`robot.arm.config`, :mod:`robot.gripper.config`, :mod:`robot.cameras.configs`)."""

    arm: FrankyArmConfig
    gripper: FrankyGripperConfig
    cameras: Mapping[CameraKey, CameraConfig]

    def __post_init__(self) -> None:
        if set(self.cameras) != set(CAMERA_KEYS):
            raise ValueError(f"a cell has the cameras {CAMERA_KEYS}, got {tuple(self.cameras)}")
        if self.gripper.host != self.arm.host:
            raise ValueError(
                f"the hand is the arm's: its host {self.gripper.host!r} must be the arm's "
                f"{self.arm.host!r}"
            )

    @classmethod
    def simulated(cls, rig: SimRig) -> CellConfig:
        """The simulated rig's cell: franky-sim on an ordinary kernel, cameras on its channel."""
        at = {"host": rig.channel.host, "port": rig.channel.port}
        return cls(
            arm=FrankyArmConfig(rig.robot_host, enforce_realtime=False),
            gripper=FrankyGripperConfig(rig.robot_host),
            cameras={key: SimCameraConfig(RIG_CAMERA[key], **at) for key in CAMERA_KEYS},
        )


class Cell:
    """Arm, gripper and cameras, connected together (a context manager).

    ``latch`` is the cell's one stop (:mod:`robot.safety.estop`), shared by the arm and the hand:
    :meth:`stop` trips it and halts both; every command is refused until it is released.
    """

    def __init__(
        self,
        arm: FrankyArm,
        gripper: FrankyGripper,
        cameras: dict[str, Camera],
        calibration: Calibration,
    ):
        self.arm, self.gripper, self.cameras, self.calibration = arm, gripper, cameras, calibration
        self.kinematics = arm.kinematics
        if gripper.latch is not arm.latch:
            raise ValueError("the arm and the hand of a cell must share one StopLatch")
        self.latch: StopLatch = arm.latch

    @classmethod
    def from_config(cls, config: CellConfig, calibration: Calibration) -> Cell:
        """The cell ``config`` describes, its cameras on the mounts ``calibration`` gives (not
        connected yet)."""
        latch = StopLatch()
        arm = make_arm(config.arm, latch=latch)
        gripper = make_gripper(config.gripper, latch=latch)
        mounts: dict[CameraKey, Mount] = {
            "fix": FixedMount(calibration.T_base_fix),
            "eih": EyeInHandMount(lambda: arm.state().q, FR3Kinematics(), calibration.T_flange_eih),
        }
        cameras = {key: make_camera(cam, mounts[key]) for key, cam in config.cameras.items()}
        return cls(arm, gripper, cameras, calibration)

    @classmethod
    def simulated(cls, rig: SimRig, calibration: Calibration | None = None) -> Cell:
        """A cell on a running :class:`robot.sim.process.SimRig`."""
        return cls.from_config(CellConfig.simulated(rig), calibration or rig.nominal_calibration())

    def stop(
        self, reason: str = "emergency stop", *, on_preempted: Callable[[], None] | None = None
    ) -> float:
        """Latch the stop, then halt the arm and the hand; returns the seconds it took. The
        latch holds even when halting fails (a lost arm raises its error after the hand).
        ``on_preempted()`` is called as soon as the arm's motion is preempted."""
        t0 = time.perf_counter()
        self.latch.trip(reason)
        try:
            self.arm.stop(reason, on_preempted=on_preempted)
        finally:
            try:
                self.gripper.stop(reason)
            except GripperError as e:  # the hand may be idle; the arm is what must stop
                log.debug("gripper stop: %s", e)
        return time.perf_counter() - t0

    def connect(self) -> None:
        self.arm.connect()
        self.gripper.connect()
        for cam in self.cameras.values():
            cam.connect()
        log.info("cell connected; calibration: %s", self.calibration.source)

    def disconnect(self) -> None:
        for cam in self.cameras.values():
            cam.disconnect()
        self.gripper.disconnect()
        self.arm.disconnect()

    def __enter__(self) -> Cell:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def capture(
        self, *, fresh: bool = True, timeout: float = 5.0, cameras: tuple[str, ...] = ("fix", "eih")
    ) -> dict[str, RGBDFrame]:
        """A frame from each camera (keys ``"fix"``, ``"eih"``). With ``fresh``, each frame
        was exposed after this call (:meth:`~robot.cameras.base.CameraBase.read_fresh`: the
        arm at rest now is at rest in it). ``cameras`` limits the capture to some of them."""
        frames = {}
        for key in cameras:
            cam = self.cameras[key]
            frames[key] = cam.read_fresh(timeout=timeout) if fresh else cam.read(timeout=timeout)
        return frames
