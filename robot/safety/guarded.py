"""Motions that pass the keep-out and collision checks before the arm's own limit and
workspace checks.

:class:`GuardedArm` wraps an :class:`robot.arm.base.Arm`: a joint motion is checked along the
path franky will command (:func:`robot.arm.dynamics.commanded_path`: its trajectory generator
synchronises the joints in time, so the path bows up to ~7 mm off the straight line), a
Cartesian goal through its IK solution, a linear motion along the line (and its IK); only then
is the arm asked, and the arm checks the joint limits and the workspace again. The path is
planned from the measured ``q`` (franky plans from its last command, within the settling
tolerance of it at rest).
Each is checked twice: against the keep-out zones (:mod:`robot.safety.keepout`, the arm as
spheres) and with the whole robot (every link, the hand at its width, the held fruit) against
``checker``'s world (:mod:`robot.safety.collision`): the keep-out zones as primitives always,
and what the cameras saw of the tree once an attempt sets it (``checker.set_world``). The arm
refuses to touch what stops it (``rigid``: bark, branches; the zones); other fruit are the
planner's to rank (a slowed hand brushes past them). A motion that starts in contact (a hand
a branch stopped) may leave it: it is held to the check from its first clear sample on. A
refusal raises :class:`robot.safety.keepout.KeepOutError` (:class:`CollisionRefused` for the
world) and counts it in ``refusals``.

A joint motion whose straight path the whole-robot check refuses is not refused at once: when
it starts clear, :class:`robot.planning.joint_planner.JointPlanner` looks for a way round
(time-bounded, in the joint ranges the arm reaches, every segment checked by the same
checker) and the arm runs it as one waypoint motion, each segment checked again here before
it is commanded (:meth:`GuardedArm.move_joint_path`). The straight motion stays the first
choice whenever it is clear; ``detours=None`` refuses instead. Each planned detour is kept in
``detours`` (newest last), and ``planning_s`` adds up the seconds spent planning them (the
ones that found no way round too).

A stopped cell (the arm's :class:`robot.safety.estop.StopLatch`) is refused first, so no time goes
into checking a motion that cannot run; the arm checks the latch again, atomically with the
command (a stop that comes during the checks still refuses it).
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Sequence
from typing import Any, Unpack

import numpy as np

from robot.arm.base import Arm, MotionOptions, MotionRefused, MotionStopped, checked_waypoints
from robot.arm.dynamics import commanded_path
from robot.planning.joint_planner import JointPath, JointPlanner, PlannerSettings, PlanningError
from robot.safety import limits
from robot.safety.collision import MARGIN, CollisionChecker, RobotCollision
from robot.safety.keepout import KeepOut, KeepOutError
from robot.safety.motion_checks import LINEAR_PATH_SAMPLES, check_tcp_target, interpolate
from robot.safety.world_model import WorldModel

GUARD_BLOCKS = ("rigid", "zone")  # what a guarded motion must not touch
# The straight motion was just refused, so not tried again. A detour gets half a second to
# search and one in all (the planner's default is 100 ms: with the fixed-resolution check, 8-10
# ms a segment on the 2-core VM, that saw a dozen segments; the certified check of issue 19 is
# 2-16 times faster, measured in `pickpoint bench planning`, and the budget stays a bound).
DETOURS = PlannerSettings(try_straight=False, solve_budget_s=0.5, total_budget_s=1.0)

log = logging.getLogger(__name__)


class CollisionRefused(KeepOutError):
    """A motion would bring the robot within the margin of an obstacle or a keep-out zone."""


def path_collision(
    checker: CollisionChecker, path: Sequence[np.ndarray], steps: Sequence[int] | None = None
) -> str | None:
    """What the motion through the configurations ``path`` touches first, or None. ``steps``:
    which step of the motion (0-based) each piece of ``path`` belongs to (default: each piece
    a step of its own), for the message. From a configuration in contact, the samples until
    the first clear one are not held against it."""
    path = np.asarray(path, dtype=np.float64)
    steps = list(range(len(path) - 1)) if steps is None else list(steps)
    n_steps = steps[-1] + 1 if steps else 1
    if not checker.config_free(path[0]):
        start = _first_clear(checker, path)
        if start is None:
            return f"from contact: it never comes clear ({checker.collision(path[-1])})"
        k, q = start  # (k: the piece q starts; past the last piece, q is the end)
        path, steps = np.vstack([q[None], path[k + 1 :]]), steps[k:]
        if len(path) < 2:
            return None
    found = checker.path_collision(path)
    if found is None:
        return None
    k, fraction, what = found
    step = steps[k]
    pieces = [i for i, s in enumerate(steps) if s == step]
    at = (k - pieces[0] + fraction) / len(pieces)
    where = f"{at:.0%} of step {step + 1}" if n_steps > 1 else f"{at:.0%}"
    margin = checker.margin if what.margin is None else what.margin
    return f"at {where}: {what} (margin {margin * 1e3:.0f} mm)"


def _first_clear(checker: CollisionChecker, path: np.ndarray) -> tuple[int, np.ndarray] | None:
    """``(piece, configuration)``: the first clear sample of ``path`` and the piece it starts
    (the piece's end: the next piece's start), or None when none is clear."""
    for i, (a, b) in enumerate(itertools.pairwise(path)):
        n = checker.samples(a, b)
        for k in range(1, n + 1):
            q = a + (k / n) * (b - a)
            if checker.config_free(q):
                return (i, q) if k < n else (i + 1, b)
    return None


def commanded(
    robot: RobotCollision, waypoints: Sequence[np.ndarray], dynamics_factor: float
) -> tuple[np.ndarray, list[int]]:
    """The path the arm's joint motion through ``waypoints`` (from rest to rest at each, the
    first where the arm is) takes, as :func:`robot.arm.dynamics.commanded_path`'s polyline,
    with the step each of its pieces belongs to."""
    path, steps = [np.asarray(waypoints[0], dtype=np.float64)], []
    for i, (a, b) in enumerate(itertools.pairwise(waypoints)):
        piece = commanded_path(a, b, dynamics_factor, robot.lever)
        path.extend(piece[1:])
        steps += [i] * (len(piece) - 1)
    return np.stack(path), steps


class GuardedArm:
    """An arm whose motions pass the keep-out check first (see the module docstring)."""

    def __init__(
        self,
        arm: Arm,
        keepout: KeepOut,
        *,
        robot: RobotCollision | None = None,
        detours: PlannerSettings | None = DETOURS,
    ):
        self.arm, self.keepout = arm, keepout
        self.kinematics = arm.kinematics
        self.refusals: list[str] = []
        world = WorldModel(zones=keepout.zones, zone_margin=keepout.margin)
        self.checker = CollisionChecker(world, robot, blocking=GUARD_BLOCKS, margin=MARGIN)
        self.planner = JointPlanner(self.checker, detours) if detours is not None else None
        self.detours: list[JointPath] = []
        self.planning_s = 0.0  # seconds spent planning detours, found or not (for the trial)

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
        q_now = self.arm.state().q
        try:
            self.keepout.check_joint_path(q_now, q)
            touches = path_collision(self.checker, *self._commanded([q_now, q], kw))
        except KeepOutError as e:
            self._refuse(e)
        if touches is not None:
            return self.move_joint_path(self._detour(q_now, q, touches)[1:], **kw)
        try:
            return self.arm.move_joints(q, **kw)
        except MotionRefused as e:
            self._refuse(e)

    def _commanded(
        self, waypoints: Sequence[np.ndarray], kw: MotionOptions
    ) -> tuple[np.ndarray, list[int]]:
        """The path franky will command through ``waypoints`` at the motion's dynamics
        factor (:func:`commanded`): what is checked, not the straight line."""
        factor = kw.get("dynamics_factor")
        if factor is None:
            factor = getattr(self.arm, "dynamics_factor", limits.DEFAULT_DYNAMICS_FACTOR)
        return commanded(self.checker.robot, waypoints, factor)

    def _detour(self, q_now: np.ndarray, q: np.ndarray, touches: str) -> np.ndarray:
        """The planner's way round a straight joint motion that ``touches`` something (its
        waypoints, ``q_now`` first), or the refusal saying why there is none."""
        why = f"joint motion refused {touches}"
        if self.planner is None:
            self._refuse(CollisionRefused(why))
        if not self.checker.config_free(q_now):  # (from contact: only straight out)
            self._refuse(CollisionRefused(f"{why}; no way round from a contact"))
        t0 = time.perf_counter()
        try:
            path = self.planner.plan(q_now, np.asarray(q, dtype=np.float64))
        except PlanningError as e:
            self._refuse(CollisionRefused(f"{why}; no way round: {e}"))
        finally:
            self.planning_s += time.perf_counter() - t0
        self.detours.append(path)
        log.info(
            "the straight joint motion touches %s: going round it through %d waypoints "
            "(planned in %.0f ms)",
            touches,
            len(path.waypoints) - 2,
            path.total_s * 1e3,
        )
        return path.waypoints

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
        state = self.arm.state()
        poses = [T for _, T in interpolate(state.T_base_tcp, T_base_tcp, LINEAR_PATH_SAMPLES)]
        try:
            self.keepout.check_tcp_path(poses)
            path = self.checker.tcp_path(poses, state.q)
        except KeepOutError as e:
            self._refuse(e)
        except ValueError as e:  # (no IK along it: it cannot be checked)
            self._refuse(MotionRefused(f"linear path refused: {e}"))
        touches = path_collision(self.checker, path)
        if touches is not None:
            self._refuse(CollisionRefused(f"linear path refused {touches}"))
        try:
            return self.arm.move_linear(T_base_tcp, **kw)
        except MotionRefused as e:
            self._refuse(e)

    def move_joint_path(self, waypoints: np.ndarray, **kw: Unpack[MotionOptions]) -> np.ndarray:
        """Through ``waypoints`` (n, 7), rad: each within the limits and every segment, from
        where the arm is, through the keep-out check and the whole-robot check (as
        :meth:`move_joints` checks its one) before the arm is asked."""
        self._not_stopped()
        try:
            path = checked_waypoints(waypoints)
        except MotionRefused as e:
            self._refuse(e)
        q = q_now = self.arm.state().q
        for i, q1 in enumerate(path):
            try:
                self.keepout.check_joint_path(q, q1)
            except KeepOutError as e:
                self._refuse(KeepOutError(f"joint path segment {i + 1}/{len(path)}: {e}"))
            q = q1
        touches = path_collision(self.checker, *self._commanded([q_now, *path], kw))
        if touches is not None:
            self._refuse(CollisionRefused(f"joint path refused {touches}"))
        try:
            return self.arm.move_joint_path(path, **kw)
        except MotionRefused as e:
            self._refuse(e)
