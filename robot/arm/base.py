"""The arm's contract: the :class:`Arm` protocol every driver meets, the :class:`ArmState` it
reports, and the errors it raises (:class:`ArmError` and its kinds). Poses are 4×4 float64
transforms in the robot's ``base`` frame; ``T_base_tcp`` is the Franka Hand TCP. Joint
positions are radians (7,), velocities rad/s, times seconds."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, Self, TypedDict, runtime_checkable

import numpy as np

from robot.safety import limits
from robot.safety.estop import StopLatch

log = logging.getLogger(__name__)


class ArmError(RuntimeError):
    """Something went wrong with the arm; the message says what and where."""


class ArmConnectionError(ArmError):
    """The FR3 cannot be reached or the connection was lost; the message names the host."""


class ReflexError(ArmError):
    """The robot aborted a motion; recovery was tried once (``recovered`` says if it worked)."""

    def __init__(self, message: str, *, recovered: bool):
        super().__init__(message)
        self.recovered = recovered


class MotionStopped(ArmError):
    """The motion was cut short by :meth:`FrankyArm.stop`."""


class MotionTimeout(ArmError):
    """A blocking motion did not finish in time (e.g. pushing against an obstacle that a
    simulator without collision reflexes lets it push against); the arm was stopped."""


class MotionRefused(limits.LimitError, ArmError):
    """A motion target violates the joint limits or the workspace; nothing moved."""


@dataclass(frozen=True)
class ArmState:
    """A snapshot of the arm.

    Attributes:
        q: joint positions (7,), rad. dq: joint velocities (7,), rad/s.
        T_base_flange, T_base_tcp: 4×4, base frame, from our FR3Kinematics at ``q``.
        time_s: the controller's timestamp, s (monotonic; its zero is not wall time).
    """

    q: np.ndarray
    dq: np.ndarray
    T_base_flange: np.ndarray
    T_base_tcp: np.ndarray
    time_s: float


SETTLE_TIME_CONSTANT_S = 0.3  # s; |dq| × this bounds the joint error still to settle
# (franky-sim: error/|dq| is 0.1 s early on, up to 0.3 s in the friction-slowed tail)
SETTLE_POLL_S = 0.02  # s between samples in wait_for_rest


def wait_for_rest(
    state: Callable[[], ArmState],
    tolerance_rad: float,
    deadline: float,
    until: Callable[[ArmState], bool] | None = None,
) -> bool:
    """Sample ``state()`` until the joints rest, or ``until(state)`` holds; False once
    ``time.monotonic()`` passes ``deadline``.

    At rest every |dq| < ``tolerance_rad / SETTLE_TIME_CONSTANT_S`` and q moved less than that
    over :data:`SETTLE_POLL_S`, so less than about ``tolerance_rad`` is still to go.
    """
    v_max = tolerance_rad / SETTLE_TIME_CONSTANT_S
    q_prev = None
    while True:
        s = state()
        if until is not None and until(s):
            return True
        if (
            q_prev is not None
            and np.max(np.abs(s.dq)) < v_max
            and np.max(np.abs(s.q - q_prev)) < v_max * SETTLE_POLL_S
        ):
            return True
        if time.monotonic() > deadline:
            log.warning("not settled in time: |dq| %.4f rad/s", np.abs(s.dq).max())
            return False
        q_prev = s.q
        time.sleep(SETTLE_POLL_S)


def checked_waypoints(waypoints: np.ndarray) -> np.ndarray:
    """``waypoints`` as an (n, 7) float array, n ≥ 1, every one within the joint limits
    (:func:`limits.check_joint_target`), else :class:`MotionRefused` naming the waypoint."""
    path = np.asarray(waypoints, dtype=np.float64)
    if path.ndim != 2 or path.shape[0] < 1 or path.shape[1] != limits.N_JOINTS:
        raise MotionRefused(
            f"a joint path needs (n, {limits.N_JOINTS}) waypoints, n ≥ 1; got shape {path.shape}"
        )
    for i, q in enumerate(path):
        try:
            limits.check_joint_target(q)
        except limits.LimitError as e:
            raise MotionRefused(f"joint path refused at waypoint {i + 1}/{len(path)}: {e}") from e
    return path


class MotionOptions(TypedDict, total=False):
    """The options every motion of an :class:`Arm` takes, as a wrapper passes them on."""

    dynamics_factor: float | None
    asynchronous: bool


@runtime_checkable
class Arm(Protocol):
    """A 7-joint arm; poses are ``T_base_tcp`` (4×4, metres, base frame), joints radians.
    ``latch`` is the cell's stop: :meth:`stop` trips it, and no motion starts while tripped."""

    latch: StopLatch

    @property
    def is_connected(self) -> bool: ...
    def connect(self) -> None: ...
    def disconnect(self) -> None: ...
    def __enter__(self) -> Self: ...
    def __exit__(self, *exc: object) -> None: ...
    def state(self) -> ArmState: ...
    def move_joints(
        self, q: np.ndarray, *, dynamics_factor: float | None = None, asynchronous: bool = False
    ) -> np.ndarray: ...
    def move_joint_path(
        self,
        waypoints: np.ndarray,
        *,
        dynamics_factor: float | None = None,
        asynchronous: bool = False,
    ) -> np.ndarray: ...
    def move_to_pose(
        self,
        T_base_tcp: np.ndarray,
        *,
        q_hint: np.ndarray | None = None,
        dynamics_factor: float | None = None,
        asynchronous: bool = False,
    ) -> np.ndarray: ...
    def move_linear(
        self,
        T_base_tcp: np.ndarray,
        *,
        dynamics_factor: float | None = None,
        asynchronous: bool = False,
    ) -> np.ndarray: ...
    def wait(self, timeout: float | None = None) -> bool: ...
    def finish(self) -> None: ...
    def wait_settled(
        self,
        tolerance_rad: float = 1e-3,
        timeout: float = 3.0,
        *,
        until: Callable[[ArmState], bool] | None = None,
    ) -> bool: ...
    def stop(
        self, reason: str = "emergency stop", *, on_preempted: Callable[[], None] | None = None
    ) -> None: ...
    def recover(self) -> bool: ...
