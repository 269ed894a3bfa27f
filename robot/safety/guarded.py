"""Motions that pass the keep-out check before the arm's own limit and workspace checks.

:class:`GuardedArm` wraps an :class:`robot.arm.base.Arm`: a joint motion is checked along its
(sampled) joint path, a Cartesian goal through its IK solution, a linear motion along the line;
only then is the arm asked, and the arm checks the joint limits and the workspace again. A
refusal raises :class:`robot.safety.keepout.KeepOutError` and counts it in ``refusals``.

A stopped cell (the arm's :class:`robot.safety.estop.StopLatch`) is refused first, so no time goes
into checking a motion that cannot run; the arm checks the latch again, atomically with the
command (a stop that comes during the checks still refuses it).
"""

from __future__ import annotations

from typing import Any, Unpack

import numpy as np

from robot.arm.base import Arm, MotionOptions, MotionRefused, MotionStopped, checked_waypoints
from robot.safety import limits
from robot.safety.keepout import KeepOut, KeepOutError
from robot.safety.motion_checks import LINEAR_PATH_SAMPLES, check_tcp_target, interpolate


class GuardedArm:
    """An arm whose motions pass the keep-out check first (see the module docstring)."""

    def __init__(self, arm: Arm, keepout: KeepOut):
        self.arm, self.keepout = arm, keepout
        self.kinematics = arm.kinematics
        self.refusals: list[str] = []

    def _not_stopped(self) -> None:
        if self.arm.latch.tripped:
            raise MotionStopped(
                f"the cell is stopped ({self.arm.latch.reason}): no motion until the operator "
                "resets it (resume, home or cancel)"
            )

    def __getattr__(self, name: str) -> Any:  # state, wait, wait_settled, stop, recover, …
        return getattr(self.arm, name)

    def _refuse(self, e: limits.LimitError) -> None:
        self.refusals.append(str(e))
        raise e

    def move_joints(self, q: np.ndarray, **kw: Unpack[MotionOptions]) -> np.ndarray:
        self._not_stopped()
        try:
            self.keepout.check_joint_path(self.arm.state().q, q)
        except KeepOutError as e:
            self._refuse(e)
        try:
            return self.arm.move_joints(q, **kw)
        except MotionRefused as e:
            self._refuse(e)

    def move_to_pose(
        self,
        T_base_tcp: np.ndarray,
        *,
        q_hint: np.ndarray | None = None,
        **kw: Unpack[MotionOptions],
    ) -> np.ndarray:
        self._not_stopped()
        try:
            T = check_tcp_target(self.arm.workspace, self.kinematics.T_flange_tcp, T_base_tcp)
        except limits.LimitError as e:
            self._refuse(MotionRefused(str(e)))
        ik = self.kinematics.ik(T, self.arm.state().q if q_hint is None else q_hint, max_restarts=3)
        if not ik.success:
            self._refuse(MotionRefused(f"TCP target refused: {ik.message}"))
        return self.move_joints(ik.q, **kw)

    def move_linear(self, T_base_tcp: np.ndarray, **kw: Unpack[MotionOptions]) -> np.ndarray:
        self._not_stopped()
        T0 = self.arm.state().T_base_tcp
        try:
            self.keepout.check_tcp_path(
                [T for _, T in interpolate(T0, T_base_tcp, LINEAR_PATH_SAMPLES)]
            )
        except KeepOutError as e:
            self._refuse(e)
        try:
            return self.arm.move_linear(T_base_tcp, **kw)
        except MotionRefused as e:
            self._refuse(e)

    def move_joint_path(self, waypoints: np.ndarray, **kw: Unpack[MotionOptions]) -> np.ndarray:
        """Through ``waypoints`` (n, 7), rad: each within the limits and every segment, from
        where the arm is, through the keep-out check (as :meth:`move_joints` checks its one)
        before the arm is asked."""
        self._not_stopped()
        try:
            path = checked_waypoints(waypoints)
        except MotionRefused as e:
            self._refuse(e)
        q = self.arm.state().q
        for i, q1 in enumerate(path):
            try:
                self.keepout.check_joint_path(q, q1)
            except KeepOutError as e:
                self._refuse(KeepOutError(f"joint path segment {i + 1}/{len(path)}: {e}"))
            q = q1
        try:
            return self.arm.move_joint_path(path, **kw)
        except MotionRefused as e:
            self._refuse(e)
