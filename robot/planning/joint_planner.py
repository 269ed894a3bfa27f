"""A planner in the FR3's joint space for the moves a straight joint motion cannot make.

:class:`JointPlanner` asks OMPL (the ``ompl`` wheel's Python bindings) for a path from one
configuration to another within the joint ranges the arm reaches (:data:`limits.Q_MIN` …
:data:`limits.Q_MAX`, joint 6 stopped at 4.5169 rad as franky-sim's FR3 is), shortcuts it with
OMPL's ``PathSimplifier`` and returns its joint waypoints (radians, ``(n, 7)``, start and goal
included). What is free comes from a :class:`StateValidity` (the whole-robot collision checker,
or any other): a configuration through :meth:`StateValidity.config_free`, a straight joint-space
segment through :meth:`StateValidity.segment_free`, which the planner uses as OMPL's motion
validator, so every edge it keeps was checked as the checker checks a segment.

The straight segment is tried first: when it is free the answer is ``[start, goal]`` and no
search runs. The search has a budget (:attr:`PlannerSettings.solve_budget_s`, default 100 ms)
and the whole call a hard total (:attr:`PlannerSettings.total_budget_s`): a search that leaves
nothing of the total is a ``timeout``, the shortcutting gets at most half of what is left, and
the final check follows. OMPL checks its termination condition between iterations, so a
search ends at most one iteration (a handful of segment checks) after its budget.

A search path of at most :data:`GREEDY_UP_TO` states (RRT-Connect's usual 3–7 here) is
shortcut greedily instead (from each vertex kept, on to the farthest later one a free segment
reaches: a handful of segment checks, where OMPL's rounds of random tries took 10–200 ms of
long segments near the obstacle on the benchmark's problems, a single round past the budget),
stopping at the shortcutting's budget; a path of more states gets OMPL's.
The returned path is checked again, segment by segment, through ``segment_free`` and the joint
limits (never trusting the simplifier): when OMPL's shortcut path fails that check (seen now
and then), the search's own path is shortcut greedily through ``segment_free`` instead and
checked again; a path that fails the check is never returned. Every failure raises
:class:`PlanningError` with a reason (:data:`REASONS`) and a message that says why.

Franky executes the waypoints as one ``JointWaypointMotion`` that stops at each of them, so
each straight segment is the joint motion that was checked; fewer waypoints is a faster motion,
which is why the shortcut path is not B-spline-smoothed into many small ones.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from robot.planning.ompl_glue import Counted, SegmentValidator, q_of, state_of, waypoints_of
from robot.safety import limits

log = logging.getLogger(__name__)

REASONS = ("limits", "start_in_collision", "goal_in_collision", "no_solution", "timeout", "path")
STEP_TRIES = 8  # random tries per shortcutting step (each a segment check or two)
QUIET_ROUNDS = 2  # shortcutting ends after this many rounds without a change
SMOOTH_STEPS = 2  # B-spline smoothing passes per round
GREEDY_UP_TO = 12  # a search path of at most this many states is shortcut greedily
START_SLACK_RAD = 0.005  # a start this far past a joint's limit is an arm resting on it
PLANNERS: dict[str, Callable[[Any], Any]] = {
    "RRTConnect": og.RRTConnect,
    "RRT": og.RRT,
    "AORRTC": og.AORRTC,
    "LBKPIECE1": og.LBKPIECE1,  # (lazy: edges checked once a path is found)
    "BKPIECE1": og.BKPIECE1,
}


@runtime_checkable
class StateValidity(Protocol):
    """What the planner asks of a collision checker. ``q``: joint positions (7,), rad."""

    def config_free(self, q: np.ndarray) -> bool:
        """True if the robot at ``q`` touches nothing it must not."""
        ...

    def segment_free(self, q0: np.ndarray, q1: np.ndarray) -> bool:
        """True if the straight joint-space motion ``q0 → q1`` is free all along."""
        ...


class PlanningError(RuntimeError):
    """No path was found; ``reason`` is one of :data:`REASONS`, the message says why."""

    def __init__(self, message: str, *, reason: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class PlannerSettings:
    """How the planner searches.

    Attributes:
        solve_budget_s: the search's time, s (OMPL's termination condition).
        total_budget_s: the whole call's, s: checks, search, shortcutting, the final check.
        simplify_budget_s: the most the shortcutting may take, s (less if the total is near).
        planner: a key of :data:`PLANNERS`.
        range_rad: the planner's step (0: OMPL's default, a fifth of the space's extent).
        margin_rad: kept clear of each joint limit.
        try_straight: try the straight segment first.
        smooth: also round the corners (OMPL's B-spline smoothing, then the vertices it added
            dropped again where a line is free): a shorter path in joint space, but with more
            waypoints, and franky stops at every one.
    """

    solve_budget_s: float = 0.1
    total_budget_s: float = 0.25
    simplify_budget_s: float = 0.05
    planner: str = "RRTConnect"
    range_rad: float = 0.0
    margin_rad: float = 0.0
    try_straight: bool = True
    smooth: bool = False

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"unknown planner {self.planner!r}; known: {', '.join(PLANNERS)}")
        if not 0 < self.solve_budget_s <= self.total_budget_s:
            raise ValueError(
                f"the solve budget ({self.solve_budget_s} s) must be positive and within the "
                f"total ({self.total_budget_s} s)"
            )


@dataclass(frozen=True)
class JointPath:
    """A planned path and what it cost.

    Attributes:
        waypoints: (n, 7) joint positions, rad, from the start to the goal (n ≥ 2).
        straight: the straight segment was free (no search ran).
        solve_s, simplify_s, total_s: seconds in the search, the shortcutting, the whole call.
        raw_waypoints: the search's path's length before shortcutting.
        config_checks, segment_checks: calls of the validity checker's two methods.
        check_s: seconds spent inside those calls.
        planner: which OMPL planner searched.
    """

    waypoints: np.ndarray
    straight: bool
    solve_s: float
    simplify_s: float
    total_s: float
    raw_waypoints: int
    config_checks: int
    segment_checks: int
    check_s: float
    planner: str = field(default="RRTConnect")
    shortcut_rejected: bool = False  # OMPL's shortcut failed the final check; ours was used

    @property
    def length_rad(self) -> float:
        """The path's length in joint space (sum of the segments' Euclidean norms), rad."""
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())


class JointPlanner:
    """Plans joint paths free by ``validity`` (see the module docstring)."""

    def __init__(self, validity: StateValidity, settings: PlannerSettings | None = None):
        self.validity = validity
        self.settings = settings or PlannerSettings()
        self.lower = limits.Q_MIN + self.settings.margin_rad
        self.upper = limits.Q_MAX - self.settings.margin_rad
        ou.setLogLevel(ou.LOG_ERROR)  # OMPL prints to stdout; our errors say what went wrong

    def plan(self, q_start: np.ndarray, q_goal: np.ndarray) -> JointPath:
        """A free path ``q_start → q_goal`` (each (7,), rad), or :class:`PlanningError`."""
        t0 = time.perf_counter()
        s = self.settings
        start, goal = (
            self._in_limits(self._on_limits(q_start), "start"),
            self._in_limits(q_goal, "goal"),
        )
        counted = Counted(self.validity.config_free, self.validity.segment_free)
        for q, name in ((start, "start"), (goal, "goal")):
            free = counted.config_free(q)
            counted.raise_kept()
            if not free:
                raise PlanningError(
                    f"the {name} configuration {np.round(q, 3).tolist()} rad is in collision",
                    reason=f"{name}_in_collision",
                )
        if s.try_straight and counted.segment_free(start, goal):
            return self._result(np.stack([start, goal]), True, 0.0, 0.0, t0, 2, counted)
        counted.raise_kept()
        raw, si, solve_s = self._search(start, goal, counted, t0)
        left = s.total_budget_s - (time.perf_counter() - t0)
        if left <= 0:
            raise PlanningError(
                f"the search took the whole {s.total_budget_s * 1e3:.0f} ms total", reason="timeout"
            )
        t1 = time.perf_counter()
        if raw.getStateCount() <= GREEDY_UP_TO:  # (a few vertices: one greedy pass is enough)
            deadline = t1 + min(s.simplify_budget_s, 0.5 * left)
            waypoints = self._greedy(waypoints_of(raw), counted, deadline)
        else:
            path = self._shortcut(raw, si, counted, min(s.simplify_budget_s, 0.5 * left))
            waypoints = waypoints_of(path)
        simplify_s = time.perf_counter() - t1
        rejected = not self._valid(waypoints, counted)
        if rejected:  # seen on RRT-Connect's paths now and then (OMPL's partial shortcuts)
            log.info("the shortcut path failed its final check; shortcutting the search's own")
            waypoints = self._greedy(waypoints_of(raw), counted)
            if not self._valid(waypoints, counted):
                raise PlanningError(
                    "the planned path failed its final segment-by-segment check", reason="path"
                )
        result = self._result(
            waypoints, False, solve_s, simplify_s, t0, raw.getStateCount(), counted
        )
        return dataclasses.replace(result, shortcut_rejected=rejected)

    def _greedy(
        self, waypoints: np.ndarray, counted: Counted, deadline: float = np.inf
    ) -> np.ndarray:
        """From each vertex kept, on to the farthest later one a free segment reaches; past
        ``deadline`` (perf_counter s) the rest of ``waypoints`` as it is (its segments are the
        search's, each checked)."""
        out, i = [waypoints[0]], 0
        while i < len(waypoints) - 1:
            if time.perf_counter() > deadline:
                out.extend(waypoints[i + 1 :])
                break
            j = len(waypoints) - 1
            while j > i + 1 and not counted.segment_free(waypoints[i], waypoints[j]):
                j -= 1
            out.append(waypoints[j])
            i = j
        counted.raise_kept()
        return np.stack(out)

    def _on_limits(self, q_start: np.ndarray) -> np.ndarray:
        """The start, where the arm is: an arm resting on a joint's limit can read a hair past
        it (a trial's arm stood at joint 6's upper limit, 4.5169 rad, and its planning was
        refused as above it). Within :data:`START_SLACK_RAD` of the bounds it is taken as on
        them; the motion from where the arm is to the path's first waypoint is checked again
        before anything moves (:meth:`~robot.safety.guarded.GuardedArm.move_joint_path`)."""
        q = np.asarray(q_start, dtype=np.float64)
        if q.shape != (limits.N_JOINTS,) or not np.all(np.isfinite(q)):
            return q  # (refused, with its reason, by _in_limits)
        on = np.clip(q, self.lower, self.upper)
        return on if float(np.max(np.abs(on - q))) <= START_SLACK_RAD else q

    def _in_limits(self, q: np.ndarray, name: str) -> np.ndarray:
        try:
            q = limits.check_joint_target(q, margin=self.settings.margin_rad)
        except limits.LimitError as e:
            raise PlanningError(f"the {name} configuration is refused: {e}", reason="limits") from e
        return q

    def _search(
        self, start: np.ndarray, goal: np.ndarray, counted: Counted, t0: float
    ) -> tuple[Any, Any, float]:
        s = self.settings
        space = ob.RealVectorStateSpace(limits.N_JOINTS)
        bounds = ob.RealVectorBounds(limits.N_JOINTS)
        for i in range(limits.N_JOINTS):
            bounds.setLow(i, float(self.lower[i]))
            bounds.setHigh(i, float(self.upper[i]))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        si = setup.getSpaceInformation()
        setup.setStateValidityChecker(lambda state: counted.config_free(q_of(state)))
        si.setMotionValidator(SegmentValidator(si, counted.segment_free))
        setup.setStartAndGoalStates(state_of(space, start), state_of(space, goal))
        planner = PLANNERS[s.planner](si)
        if s.range_rad > 0:
            planner.setRange(s.range_rad)
        setup.setPlanner(planner)
        budget = min(s.solve_budget_s, s.total_budget_s - (time.perf_counter() - t0))
        t1 = time.perf_counter()
        status = setup.solve(ob.timedPlannerTerminationCondition(max(budget, 1e-3)))
        solve_s = time.perf_counter() - t1
        counted.raise_kept()
        if status.getStatus() != ob.PlannerStatus.EXACT_SOLUTION:
            why = status.asString()
            raise PlanningError(
                f"no path found within the {budget * 1e3:.0f} ms search budget ({why}; "
                f"{counted.configs} configurations and {counted.segments} segments checked in "
                f"{solve_s * 1e3:.0f} ms)",
                reason="no_solution",
            )
        return og.PathGeometric(setup.getSolutionPath()), si, solve_s

    def _shortcut(self, raw: Any, si: Any, counted: Counted, budget_s: float) -> Any:
        """Shortcut ``raw`` with OMPL's PathSimplifier until :data:`QUIET_ROUNDS` rounds change
        nothing or ``budget_s`` is spent. A round drops vertices, tries partial shortcuts and
        drops the vertices left on a free line (beside rope shortcutting on the benchmark's
        problems: half the time, fewer waypoints, a longer path), each step at most
        :data:`STEP_TRIES` tries and checked against the deadline before it starts; with
        ``smooth``, it also rounds the corners (B-spline) and drops the vertices that added."""
        path = og.PathGeometric(raw)
        simplifier = og.PathSimplifier(si)
        deadline = time.perf_counter() + budget_s
        steps: list[Callable[[Any], Any]] = [
            lambda p: simplifier.reduceVertices(p, STEP_TRIES),
            lambda p: simplifier.partialShortcutPath(p, STEP_TRIES),
            lambda p: simplifier.reduceVertices(p, STEP_TRIES),
        ]
        if self.settings.smooth:
            steps += [
                lambda p: simplifier.smoothBSpline(p, SMOOTH_STEPS) or True,
                lambda p: simplifier.reduceVertices(p, STEP_TRIES),
            ]
        quiet = 0
        while quiet < QUIET_ROUNDS and time.perf_counter() < deadline:
            changed = False
            for step in steps:
                if time.perf_counter() > deadline:
                    break
                changed = bool(step(path)) or changed
            counted.raise_kept()
            quiet = 0 if changed else quiet + 1
        return path

    def _valid(self, waypoints: np.ndarray, counted: Counted) -> bool:
        """Every waypoint within the limits and every segment free (the final check)."""
        inside = np.all((waypoints >= self.lower - 1e-9) & (waypoints <= self.upper + 1e-9))
        ok = bool(inside) and all(
            counted.segment_free(a, b) for a, b in itertools.pairwise(waypoints)
        )
        counted.raise_kept()
        return ok

    def _result(
        self,
        waypoints: np.ndarray,
        straight: bool,
        solve_s: float,
        simplify_s: float,
        t0: float,
        raw: int,
        counted: Counted,
    ) -> JointPath:
        total = time.perf_counter() - t0
        if total > self.settings.total_budget_s:
            log.warning(
                "planning took %.0f ms, over its %.0f ms total",
                total * 1e3,
                self.settings.total_budget_s * 1e3,
            )
        return JointPath(
            waypoints=waypoints,
            straight=straight,
            solve_s=solve_s,
            simplify_s=simplify_s,
            total_s=total,
            raw_waypoints=raw,
            config_checks=counted.configs,
            segment_checks=counted.segments,
            check_s=counted.seconds,
            planner=self.settings.planner,
        )
