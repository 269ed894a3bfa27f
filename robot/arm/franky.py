"""The FR3 driven with franky-control: :class:`FrankyArm`, the cell's :class:`~robot.arm.base.Arm`.

The same class drives the simulated FR3 (franky-sim speaks the libfranka protocol) and a real
one; only ``host`` differs. Frames and units as in :mod:`robot.arm.base`; ``T_base_tcp`` is
what :class:`~robot.kinematics.FR3Kinematics` calls ``"tcp"`` and franky the end effector.

Every motion is checked before anything moves: joint goals with
:func:`limits.check_joint_target`, Cartesian goals with :meth:`limits.Workspace.check` and IK
within the joint limits (for :meth:`FrankyArm.move_linear` also at poses along the line).
A refused target raises :class:`MotionRefused`, a :class:`limits.LimitError`.

Every motion and the stop pass through the cell's :class:`robot.safety.estop.StopLatch`: a motion
is commanded only while the stop is released, atomically with respect to :meth:`FrankyArm.stop`,
which latches it; nothing moves again until the operator releases it. franky's errors become
:class:`ArmError` subclasses (:mod:`robot.arm.franky_errors`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Self

import numpy as np

from robot.arm.base import (
    ArmConnectionError,
    ArmError,
    ArmState,
    MotionRefused,
    MotionStopped,
    MotionTimeout,
    checked_waypoints,
    wait_for_rest,
)
from robot.arm.dynamics import apply_fr3_limits
from robot.arm.franky_errors import arm_errors, checked_factor, hold_still
from robot.franky_link import CONNECT_TIMEOUT_S, connect_franky
from robot.kinematics import FR3Kinematics
from robot.safety import limits
from robot.safety.estop import StopLatch
from robot.safety.motion_checks import check_linear_path, check_tcp_target
from robot.safety.motion_checks import mm as _mm

log = logging.getLogger(__name__)

MOTION_TIMEOUT_S = 60.0  # s of wall time a blocking motion may take before it is stopped
JOIN_SLICE_S = 0.005  # s a wait joins the motion for at a time (see FrankyArm._control)


class FrankyArm:
    """The FR3 driven with franky-control, simulated (franky-sim) or real alike.

    Args:
        host: address of the robot or the franky-sim server.
        dynamics_factor: franky's relative dynamics factor for motions, in (0, 1].
        kinematics: the FR3 model for IK, checks and ``ArmState`` poses.
        workspace: where the TCP may go.
        enforce_realtime: demand a realtime kernel (``RealtimeConfig.Enforce``), as a real cell
            should; franky-sim on an ordinary kernel needs False.
        connect_timeout: seconds to wait for the robot to accept the connection.
        motion_timeout: seconds a blocking motion may take before it is stopped and
            :class:`MotionTimeout` raised.
        latch: the cell's stop, shared with the hand (default: one of its own).
    """

    def __init__(
        self,
        host: str,
        *,
        dynamics_factor: float = limits.DEFAULT_DYNAMICS_FACTOR,
        kinematics: FR3Kinematics | None = None,
        workspace: limits.Workspace | None = None,
        enforce_realtime: bool = False,
        connect_timeout: float = CONNECT_TIMEOUT_S,
        motion_timeout: float = MOTION_TIMEOUT_S,
        latch: StopLatch | None = None,
    ):
        if kinematics is None:
            kinematics = FR3Kinematics()
        self.host = host
        self.dynamics_factor = checked_factor(dynamics_factor)
        self.kinematics = kinematics
        self.workspace = workspace or limits.Workspace()
        self.enforce_realtime = enforce_realtime
        self.connect_timeout = connect_timeout
        self.motion_timeout = motion_timeout
        self.latch = latch if latch is not None else StopLatch()
        self._franky: Any = None
        self._robot: Any = None
        self._stop_epoch = 0  # bumped by stop(): a motion started before a bump was stopped
        self._motion_epoch = 0
        self._motion_action = "the last motion"
        # franky's move() and join_motion() from two threads at once crashed the process (a
        # segfault: the job joining its motion while a stop commanded the hold). Both run
        # under this lock, joins in slices of JOIN_SLICE_S so that the hold waits one slice at
        # most; robot.stop(), made to be called from another thread, takes no lock.
        self._control = threading.Lock()

    @property
    def is_connected(self) -> bool:
        return self._robot is not None

    @property
    def robot(self) -> Any:
        """The underlying ``franky.Robot``, for diagnostics."""
        return self._require()

    def connect(self) -> None:
        """Connect to the FR3 at ``host``; raises :class:`ArmConnectionError` if it cannot."""
        if self._robot is not None:
            return
        realtime = "Enforce" if self.enforce_realtime else "Ignore"

        def make(franky: Any) -> Any:
            config = getattr(franky.RealtimeConfig, realtime)
            return franky.Robot(self.host, realtime_config=config)

        timeout = self.connect_timeout
        franky, robot = connect_franky("FR3", self.host, timeout, make, ArmConnectionError)
        robot.relative_dynamics_factor = 1.0  # each motion carries the absolute factor
        apply_fr3_limits(robot)  # (franky starts with the Panda's)
        self._franky, self._robot = franky, robot
        if robot.has_errors:
            log.warning("the FR3 at %s has errors on connect; recovering", self.host)
            self.recover()
        log.info("connected to the FR3 at %s", self.host)

    def disconnect(self) -> None:
        """Stop any motion and drop the connection."""
        if self._robot is None:
            return
        try:
            if self._robot.is_in_control:
                self._halt()
        finally:
            self._robot = None
            log.info("disconnected from the FR3 at %s", self.host)

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def state(self) -> ArmState:
        """The joint state, with flange and TCP poses from our kinematics at the measured q."""
        robot = self._require()
        with self._translate("reading the state"):
            s = robot.state
        q = np.array(s.q, dtype=np.float64)
        T_base_flange = self.kinematics.fk(q, "flange")
        return ArmState(
            q=q,
            dq=np.array(s.dq, dtype=np.float64),
            T_base_flange=T_base_flange,
            T_base_tcp=T_base_flange @ self.kinematics.T_flange_tcp,
            time_s=float(s.time.to_sec()),
        )

    def move_joints(
        self, q: np.ndarray, *, dynamics_factor: float | None = None, asynchronous: bool = False
    ) -> np.ndarray:
        """Joint motion to ``q`` (7,), rad; returns the target commanded. Unless
        ``asynchronous``, returns when franky reports the motion done, with up to ~0.02 rad
        still to settle (see :meth:`wait_settled`); else see :meth:`finish`."""
        robot = self._require()
        try:
            target = limits.check_joint_target(q)
        except limits.LimitError as e:
            raise MotionRefused(f"joint target refused: {e}") from e
        motion = self._franky.JointMotion(
            target, relative_dynamics_factor=self._factor(dynamics_factor)
        )
        self._start(
            robot, motion, f"joint motion to {np.round(target, 4).tolist()} rad", asynchronous
        )
        return target

    def move_joint_path(
        self,
        waypoints: np.ndarray,
        *,
        dynamics_factor: float | None = None,
        asynchronous: bool = False,
    ) -> np.ndarray:
        """One joint motion through ``waypoints`` (n, 7), rad, stopping at each (franky's
        ``JointWaypointMotion``, timed by franky), so each segment is the joint motion
        :meth:`move_joints` makes; each waypoint checked, latched and preempted as there."""
        robot, f, path = self._require(), self._franky, checked_waypoints(waypoints)
        points, factor = [f.JointWaypoint(q) for q in path], self._factor(dynamics_factor)
        motion = f.JointWaypointMotion(points, relative_dynamics_factor=factor)
        action = f"joint path of {len(path)} waypoints to {np.round(path[-1], 4).tolist()} rad"
        self._start(robot, motion, action, asynchronous)
        return path

    def move_to_pose(
        self,
        T_base_tcp: np.ndarray,
        *,
        q_hint: np.ndarray | None = None,
        dynamics_factor: float | None = None,
        asynchronous: bool = False,
    ) -> np.ndarray:
        """Joint motion to an IK solution for ``T_base_tcp`` (seeded with ``q_hint``, else the
        current q); returns the joint target (7,), rad."""
        T = self._check_pose(T_base_tcp)
        seed = self.state().q if q_hint is None else np.asarray(q_hint, dtype=np.float64)
        result = self.kinematics.ik(T, seed)
        if not result.success:
            raise MotionRefused(f"TCP target at {_mm(T)} refused: {result.message}")
        return self.move_joints(
            result.q, dynamics_factor=dynamics_factor, asynchronous=asynchronous
        )

    def move_linear(
        self,
        T_base_tcp: np.ndarray,
        *,
        dynamics_factor: float | None = None,
        asynchronous: bool = False,
    ) -> np.ndarray:
        """Cartesian motion of the TCP along the line to ``T_base_tcp``; returns the pose sent.

        Checked first along the line (:func:`robot.safety.motion_checks.check_linear_path`):
        workspace, IK within the joint limits, no joint jumping between samples. The robot
        solves its own IK while it moves; this is our model's prediction of it. franky's
        Cartesian trajectory is near, not on, the line (seen: up to 2 % of the path length).
        """
        T = self._check_pose(T_base_tcp)
        try:
            check_linear_path(self.kinematics, self.workspace, self.state().q, T)
        except limits.LimitError as e:
            raise MotionRefused(str(e)) from e
        robot, f = self._require(), self._franky
        motion = f.CartesianMotion(
            f.Affine(T),
            f.ReferenceType.Absolute,
            relative_dynamics_factor=self._factor(dynamics_factor),
        )
        self._start(robot, motion, f"linear motion to {_mm(T)}", asynchronous)
        return T

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the motion to finish; False if ``timeout`` (s) passed first. Raises the
        motion's failure: :class:`ReflexError`, :class:`MotionStopped`, …."""
        robot, epoch = self._require(), self._motion_epoch
        end = None if timeout is None else time.monotonic() + timeout
        try:
            with self._translate(self._motion_action, epoch):
                while True:
                    left = JOIN_SLICE_S if end is None else end - time.monotonic()
                    with self._control:
                        done = bool(robot.join_motion(max(0.0, min(JOIN_SLICE_S, left))))
                    if done or (end is not None and time.monotonic() >= end):
                        break
            if epoch != self._stop_epoch:
                raise MotionStopped(f"{self._motion_action} was stopped by stop()")
        except MotionStopped:
            self._motion_epoch = self._stop_epoch  # report a stop once
            raise
        return done

    def wait_settled(
        self,
        tolerance_rad: float = 1e-3,
        timeout: float = 3.0,
        *,
        until: Callable[[ArmState], bool] | None = None,
    ) -> bool:
        """Wait for the motion to end and the joints to rest; False on timeout.

        At rest as :func:`~robot.arm.base.wait_for_rest` says: less than about
        ``tolerance_rad`` still to go.
        With ``until``, it returns True as soon as ``until(state)`` holds, at rest or not (the
        TCP near enough its goal, say: franky-sim ends a motion with up to 0.02 rad still to
        settle, which takes half a second more).
        """
        deadline = time.monotonic() + timeout
        if not self.wait(timeout):
            return False
        return wait_for_rest(self.state, tolerance_rad, deadline, until)

    def stop(
        self, reason: str = "emergency stop", *, on_preempted: Callable[[], None] | None = None
    ) -> None:
        """Emergency stop: latch the cell's stop, then halt at once and hold where the arm is.
        Safe from any thread; no motion starts again until ``latch.release()``.
        ``on_preempted`` is called once the running motion has been preempted, before the
        hold (a caller that answers a person need not wait for the hold).

        ``robot.stop()`` preempts the motion; then zero joint velocity is commanded for
        :data:`STOP_HOLD_MS` at full dynamics so the arm holds where it is. (After
        ``robot.stop()`` alone franky-sim servos on to the last commanded position, taking
        ~0.4 s to rest.) A motion being waited on raises :class:`MotionStopped`.
        """
        self.latch.trip(reason)
        self._halt(on_preempted)

    def _halt(self, on_preempted: Callable[[], None] | None = None) -> None:
        """Halt and hold (see :meth:`stop`) without latching: a motion that timed out."""
        robot, f = self._require(), self._franky
        self._stop_epoch += 1
        with self._translate("stopping"):
            robot.stop()
        if on_preempted is not None:
            on_preempted()
        with self._control:
            hold_still(f, robot)
        log.info("arm stopped")

    def recover(self) -> bool:
        """Run the robot's automatic error recovery; True if it succeeded."""
        robot = self._require()
        with self._translate("recovering from errors"):
            ok = bool(robot.recover_from_errors())
        log.info("error recovery %s", "succeeded" if ok else "failed")
        return ok

    def _require(self) -> Any:
        if self._robot is None:
            raise ArmError(f"the arm at {self.host} is not connected; call connect() first")
        return self._robot

    def _factor(self, override: float | None) -> float:
        return checked_factor(self.dynamics_factor if override is None else override)

    def _check_pose(self, T_base_tcp: np.ndarray) -> np.ndarray:
        try:
            return check_tcp_target(self.workspace, self.kinematics.T_flange_tcp, T_base_tcp)
        except limits.LimitError as e:
            raise MotionRefused(str(e)) from e

    def _start(self, robot: Any, motion: Any, action: str, asynchronous: bool) -> None:
        # checked against the stop and commanded under the latch: a stop() that comes first
        # refuses it, one that comes after bumps the epoch and preempts it
        with self.latch.clear_to_move(action, MotionStopped):
            epoch = self._stop_epoch
            log.info("%s", action)
            with self._translate(action, epoch), self._control:
                robot.move(motion, asynchronous=True)
            self._motion_epoch, self._motion_action = epoch, action
        if not asynchronous:
            self.finish()

    def finish(self) -> None:
        """Wait for the last motion to end as a blocking one does: its failure raised, and
        one still running after ``motion_timeout`` halted (:class:`MotionTimeout`)."""
        if not self.wait(self.motion_timeout):
            self._halt()
            action, s = self._motion_action, self.motion_timeout
            raise MotionTimeout(f"{action} did not finish within {s:.0f} s (blocked?); stopped")

    def _translate(self, action: str, epoch: int | None = None):
        """franky's errors while ``action`` as the arm's (:func:`arm_errors`); with ``epoch``
        (the motion's), a stop since then makes a ControlException :class:`MotionStopped`."""
        stopped = (lambda: False) if epoch is None else (lambda: epoch != self._stop_epoch)
        return arm_errors(self._franky, self.host, action, self._robot, stopped)
