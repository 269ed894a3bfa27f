"""The hand's contract: the :class:`Gripper` protocol, the :class:`GripperState` and
:class:`GraspResult` it reports, and its errors. Widths in metres, forces newtons, speeds
m/s, times seconds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Self, runtime_checkable

from robot.safety import limits
from robot.safety.estop import StopLatch

HOLDING_MIN_WIDTH = 0.005  # m; fingers closed on nothing end below this (franky-sim: 1.6 mm)


class GripperError(RuntimeError):
    """The hand failed, refused, timed out or cannot be reached; the message says which."""


class GripperConnectionError(GripperError):
    """The hand cannot be reached or the connection was lost (the robot's, as a rule)."""


class GripperStopped(GripperError):
    """The command was cut short by :meth:`FrankyGripper.stop`."""


@dataclass(frozen=True)
class GripperState:
    """The hand's state: ``width_m`` and ``max_width_m`` (m), ``is_grasped`` as the hand
    reports it (see the module docstring for why grasps are judged by width),
    ``temperature_c`` (°C), ``time_s`` (controller time, s)."""

    width_m: float
    max_width_m: float
    is_grasped: bool
    temperature_c: float
    time_s: float


@dataclass(frozen=True)
class GraspResult:
    """What a grasp did.

    Attributes:
        width_m: finger distance after the grasp, m.
        grasped: something is held (``width_m > HOLDING_MIN_WIDTH``).
        force_n: the force applied, N, after clipping into the hand's range.
        commanded_width_m: the width commanded, m, after clipping.
        speed_mps: the closing speed applied, m/s.
    """

    width_m: float
    grasped: bool
    force_n: float
    commanded_width_m: float
    speed_mps: float


@runtime_checkable
class Gripper(Protocol):
    """A parallel gripper; widths in metres, forces in newtons, speeds in m/s. ``latch`` is
    the cell's stop: :meth:`stop` trips it, and no command starts while tripped."""

    latch: StopLatch

    @property
    def is_connected(self) -> bool: ...
    def connect(self) -> None: ...
    def disconnect(self) -> None: ...
    def __enter__(self) -> Self: ...
    def __exit__(self, *exc: object) -> None: ...
    def state(self) -> GripperState: ...
    def width(self) -> float: ...
    def move(self, width: float, speed: float = limits.HAND_MAX_SPEED) -> float: ...
    def open(
        self, speed: float = limits.HAND_MAX_SPEED, *, until_width: float | None = None
    ) -> float: ...
    def grasp(
        self,
        *,
        width: float = 0.0,
        force: float = 40.0,
        speed: float = limits.HAND_MAX_SPEED,
        epsilon_inner: float = 0.005,
        epsilon_outer: float = 0.08,
    ) -> GraspResult: ...
    def stop(self, reason: str = "emergency stop") -> None: ...
