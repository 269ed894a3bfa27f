"""Where the harvest loop looks from and how it will grasp: pure planning, no motion.

:func:`observation_viewpoint` chooses the arm camera's pose (first on the grasp's approach
axis, so the approach is then one straight motion; a retry from the side and above, past the
leaves that hid the fruit); :func:`observation_views` orders the views to look from until the
arm camera sees the fruit. :func:`plan_pick` chooses the grasp — horizontal first, tilted down
for low fruit — and a pre-grasp configuration from which the straight approach and the straight
pull are continuous (IK branches differ: from some, the line in crosses a wrist singularity)
and clear of the keep-out zones, ranked by what the whole robot (:mod:`robot.safety.collision`:
every link, the hand, the held fruit on the pull) touches of the attempt's world.
:func:`straight_in` says whether the arm can go straight in from where it is.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence

import numpy as np

from localisation.observation import DEFAULT_RADIUS
from localisation.obstacles import Obstacles
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.planning.grasp import PULL_UP, GraspPlan, plan_grasp
from robot.planning.viewpoints import (
    VIEW_DISTANCE,
    NoViewpoint,
    Viewpoint,
    approach_viewpoint,
    line_of_sight_viewpoint,
    plan_viewpoint,
)
from robot.safety.clearance import Clearance, Paths, line, sweep
from robot.safety.collision import CollisionChecker, RobotCollision
from robot.safety.keepout import KeepOut, KeepOutError
from robot.safety.limits import LimitError, Workspace
from robot.safety.motion_checks import check_linear_path
from robot.safety.robot_geometry import FINGER_OPENING
from robot.safety.world_model import WorldModel

ELEVATIONS = (40.0, 30.0, 50.0, 20.0, 60.0)  # as in data collection: the learners' views
RETRY_ELEVATIONS = (25.0, 10.0, 40.0)
RETRY_AZIMUTHS = (30.0, -30.0, 45.0, -45.0)
APPROACH_PITCHES_DEG = (0.0, 20.0, 35.0)
APPROACH_YAWS_DEG = (0.0, 25.0, -25.0)  # turned about the vertical, away from the base line
MORE_YAWS_DEG = (45.0, -45.0, 60.0, -60.0)  # when none of the above is clear of the tree
MORE_PITCHES_DEG = (0.0, 20.0)
FROM_BELOW_PITCHES_DEG = (-20.0, -35.0)  # tilted up: from under a branch over the fruit
# the first ways in with the hand turned about its axis, when none of the above is clear: a
# branch beside the fruit at the fingers' height (4 of 6 refusals in a trial of the default
# cell) is passed by fingers closing on a slant
MORE_ROLLS_DEG = (45.0, -45.0)
AVOID_WITHIN_DEG = 12.0  # an approach this close to a blocked one is not tried again
IK_TOLERANCE = {"position_tolerance": 1e-4, "rotation_tolerance": 1e-3}  # 0.1 mm, 0.06°
ON_AXIS = 0.02  # m: from this close to the approach line, go straight in
MAX_RANKED = 6  # none clear: the whole robot ranks this many of the least touching hands
PULLS_UP = (PULL_UP, 0.0, -0.05)  # m the pull rises over its length, in order of preference
SEEDS = (
    Q_PARK,
    np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.785]),
    np.array([0.5, -0.2, 0.0, -1.8, 0.0, 1.7, 0.0]),
    np.array([-0.5, -0.2, 0.0, -1.8, 0.0, 1.7, 1.5]),
)


log = logging.getLogger(__name__)


class PlanError(RuntimeError):
    def __init__(self, message: str, *, unreachable: bool):
        super().__init__(message)
        self.unreachable = unreachable  # else a check refused it (keep-out, limits, path)


def observation_viewpoint(
    kin: FR3Kinematics,
    target: np.ndarray,
    T_flange_cam: np.ndarray,
    q_now: np.ndarray,
    *,
    retry: int = 0,
    first: str = "approach",
) -> Viewpoint:
    """Raises :class:`NoViewpoint` when no candidate is reachable."""
    if retry == 0 and first == "approach":
        try:
            return approach_viewpoint(kin, target, T_flange_cam, q_now, approaches=_approaches())
        except NoViewpoint:
            return plan_viewpoint(kin, target, T_flange_cam, q_now, elevations=ELEVATIONS)
    if retry == 0:
        return plan_viewpoint(kin, target, T_flange_cam, q_now, elevations=ELEVATIONS)
    return plan_viewpoint(
        kin,
        target,
        T_flange_cam,
        q_now,
        distance=VIEW_DISTANCE,
        elevations=RETRY_ELEVATIONS,
        azimuths=RETRY_AZIMUTHS,
    )


def observation_views(
    kin: FR3Kinematics,
    target: np.ndarray,
    T_flange_cam: np.ndarray,
    fixed_eye: np.ndarray,
    *,
    side_view: bool = False,
    first: str = "approach",
) -> list[Callable[[np.ndarray], Viewpoint]]:
    """The views to look for a fruit from, in order, each a planner of the current
    configuration (raising :class:`NoViewpoint`): the first view (on the grasp axis, unless
    ``side_view``), then along the fixed camera's line of sight (``fixed_eye``: its calibrated
    centre; it saw the fruit, so a camera on that line sees it too), then from the side."""
    views = [
        lambda q: observation_viewpoint(kin, target, T_flange_cam, q, first=first),
        lambda q: line_of_sight_viewpoint(kin, target, T_flange_cam, fixed_eye, q),
        lambda q: observation_viewpoint(kin, target, T_flange_cam, q, retry=1),
    ]
    return views[1:] if side_view else views


def plan_pick(
    kin: FR3Kinematics,
    keepout: KeepOut,
    workspace: Workspace,
    G: np.ndarray,
    q_now: np.ndarray,
    *,
    avoid: Sequence[np.ndarray] = (),
    obstacles: Obstacles | None = None,
    radius: float = DEFAULT_RADIUS,
    prefer: tuple[float, float] | None = None,
    world: WorldModel | None = None,
    robot: RobotCollision | None = None,
    opening: float = FINGER_OPENING,
) -> GraspPlan:
    """The grasp of the fruit at ``G`` with a checked pre-grasp configuration, or PlanError.

    Approaches come from the robot's side: horizontal, straight from the base or turned 25° to
    either side, then tilted down. ``avoid`` holds approach axes that were blocked (the hand
    stopped short of the fruit): those and any within 12° of them are skipped. ``prefer``,
    the ``(yaw°, pitch°)`` of the approach the arm already looks along (its view), goes first:
    when it is clear, the hand goes straight in from where it is.

    ``opening`` (m) is how wide the empty hand goes in (:meth:`HarvestConfig.opening_for`).
    ``world`` (the attempt's :class:`~robot.safety.world_model.WorldModel`; else made from
    ``obstacles``, what the cameras saw of the tree, and the keep-out zones) ranks the ways in:
    the first approach whose straight way in, one of whose pulls out (rising, level, falling;
    the fruit of ``radius`` in the hand) and the joint motion to whose pre-grasp from
    ``q_now`` the whole robot keeps clear of is chosen; when none is, more are tried (turned
    further, from below, the first ones with the hand turned 45° about its axis); when none of
    those is clear either, the reachable one that touches the least (its ``clearance_hits`` of
    the tree's rigid parts and the zones, ``fruit_hits`` of other fruit; fewer rigid ones break
    a tie). The hand alone, placed along the straight paths with no IK, sorts the candidates
    first (it touches no more than the whole robot)."""
    if world is None and obstacles is not None:
        world = WorldModel.from_obstacles(obstacles, keepout.zones, zone_margin=keepout.margin)
    checks = None if world is None else Clearance.of(world, radius, robot, opening)
    solver = _Solver(kin, keepout, workspace, q_now, checks)
    cos_avoid = np.cos(np.radians(AVOID_WITHIN_DEG))
    candidates: list[GraspPlan] = []
    for more in (False, True):
        if more and (checks is None or any(_clear(p) for p in candidates)):
            break
        ways = [(yaw, pitch, 0.0) for yaw, pitch in _approaches(more, first=prefer)]
        if more:
            ways += [(y, p, roll) for roll in MORE_ROLLS_DEG for y, p in _approaches(first=prefer)]
        for yaw, pitch, roll in ways:
            try:
                plans = [
                    plan_grasp(G, pitch_deg=pitch, yaw_deg=yaw, pull_up=u, roll_deg=roll)
                    for u in PULLS_UP
                ]
            except ValueError as e:
                raise PlanError(str(e), unreachable=True) from None
            if any(float(plans[0].axis @ a) > cos_avoid for a in avoid):
                solver.why, solver.unreachable = "every way in left was blocked before", False
                continue
            candidates.append(_clearest(plans, checks))
            if _clear(candidates[-1]):  # (sorted below, the clear ones stay in this order)
                found = solver.solve(len(candidates) - 1, candidates[-1])
                if found is not None and _clear(found):  # and its joint motion is clear too
                    return found
    # the clear ways in in order of preference, then the others by what they touch: a fruit
    # the hand brushes is knocked off as surely as a branch stops it (seen in the trial)
    order = sorted(range(len(candidates)), key=lambda i: _score(candidates[i]))  # (stable)
    best: GraspPlan | None = None
    for n, i in enumerate(order):
        plan = candidates[i]
        if best is not None and (_score(plan) >= _score(best) or n >= MAX_RANKED):
            break  # (sorted: no later one touches less, whatever its joint motion)
        found = solver.solve(i, plan)
        if found is not None and (best is None or _score(found) < _score(best)):
            best = found
        if best is not None and _score(best) == _score(plan):
            break  # its joint motion touches nothing more: the best there is
    if best is not None:
        if best.clearance_hits:
            log.warning(
                "no way in to %s is clear of what the cameras saw of the tree: taking the "
                "one that touches the fewest points (%d, and %d of other fruit)",
                np.round(G, 3).tolist(),
                best.clearance_hits,
                best.fruit_hits,
            )
        elif best.fruit_hits:
            log.info(
                "the way in to %s brushes another fruit (%d points)",
                np.round(G, 3).tolist(),
                best.fruit_hits,
            )
        return best
    # the tree matters most
    raise PlanError(solver.kept_out or solver.why, unreachable=solver.unreachable)


class _Solver:
    """A candidate's pre-grasp configuration (IK from the arm's configuration, then from the
    seeds) whose straight paths in and out are continuous and clear of the keep-out zones,
    with its joint motion's hits added; each candidate solved once. Keeps why the last one
    failed, for the refusal."""

    def __init__(
        self,
        kin: FR3Kinematics,
        keepout: KeepOut,
        workspace: Workspace,
        q_now: np.ndarray,
        checks: Clearance | None,
    ):
        self.kin, self.keepout, self.workspace = kin, keepout, workspace
        self.q_now, self.checks = q_now, checks
        self.why, self.unreachable, self.kept_out = "no IK solution", True, None
        self._done: dict[int, GraspPlan | None] = {}

    def solve(self, key: int, plan: GraspPlan) -> GraspPlan | None:
        if key not in self._done:
            self._done[key] = self._solve(plan)
        return self._done[key]

    def _solve(self, plan: GraspPlan) -> GraspPlan | None:
        kin = self.kin
        for seed in (self.q_now, *SEEDS):
            ik = kin.ik(plan.T_pregrasp, seed, max_restarts=2, **IK_TOLERANCE)
            if not ik.success:
                self.why = f"pre-grasp pose out of reach: {ik.message}"
                continue
            paths = None if self.checks is None else self.checks.straight_paths(plan, ik.q)
            if paths is None and self.checks is not None:  # (fails fast where IK breaks)
                self.why, self.unreachable = "no IK along the straight path in or out", False
                continue
            try:
                q_grasp = check_linear_path(kin, self.workspace, ik.q, plan.T_grasp)
                check_linear_path(kin, self.workspace, q_grasp, plan.T_detach)
                for q in (ik.q, q_grasp):
                    self.keepout.check_configuration(q, "grasp pose refused")
            except LimitError as e:
                self.why, self.unreachable = str(e), False
                if isinstance(e, KeepOutError):
                    self.kept_out = self.kept_out or self.why
                continue
            return _with_moves(plan, ik.q, self.q_now, self.checks, paths or ([], []))
        return None


def _clear(plan: GraspPlan) -> bool:
    return plan.clearance_hits == 0 and plan.fruit_hits == 0


def _score(plan: GraspPlan) -> tuple[int, int]:
    return plan.clearance_hits + plan.fruit_hits, plan.clearance_hits


def _counted(plan: GraspPlan, *hits: dict[str, int]) -> GraspPlan:
    """``plan`` with the sum of ``hits``: the tree's rigid parts and the zones, other fruit."""
    rigid = sum(h["rigid"] + h["zone"] for h in hits)
    return dataclasses.replace(plan, clearance_hits=rigid, fruit_hits=sum(h["fruit"] for h in hits))


def _with_moves(
    plan: GraspPlan, q: np.ndarray, q_now: np.ndarray, checks: Clearance | None, paths: Paths
) -> GraspPlan:
    """``plan`` with its pre-grasp configuration ``q`` and what the whole robot touches on the
    joint motion there from ``q_now``, the straight way in and the pull (``paths``)."""
    plan = dataclasses.replace(plan, q_pregrasp=q)
    return plan if checks is None else _counted(plan, *checks.motion_hits(q_now, q, paths))


def _clearest(plans: list[GraspPlan], checks: Clearance | None) -> GraspPlan:
    """Of one approach's plans (its pulls), the first whose way in and out the hand alone
    keeps clear of, else the one touching the least, with its hits. (Where the way in is not
    clear the pulls are still told apart: a rising pull that drags the held fruit along its
    own branch was taken with a level one clear, and the guard refused it.)"""
    if checks is None:
        return plans[0]
    first = plans[0]  # (the pulls share the way in)
    way_in = checks.empty_hand.hits(sweep(first.T_pregrasp, first.T_grasp))
    scored = []
    for p in plans:
        pull = checks.holding_hand.hits(sweep(p.T_grasp, p.T_detach))
        scored.append(_counted(p, way_in, pull))
        if not any(pull.values()):  # the first clear pull: no later one touches less
            break
    return min(scored, key=_score)  # (the first of equals)


def _approaches(
    more: bool = False, first: tuple[float, float] | None = None
) -> list[tuple[float, float]]:
    """Horizontal first, turned to either side before tilting down: a hand tilted down over a
    low fruit brings its palm to the branch the fruit hangs from; ``first`` (one of them)
    before all. With ``more``, the ways in tried only when none of those is clear: turned
    further, and from below."""
    if more:
        return [(yaw, pitch) for pitch in MORE_PITCHES_DEG for yaw in MORE_YAWS_DEG] + [
            (yaw, pitch) for pitch in FROM_BELOW_PITCHES_DEG for yaw in APPROACH_YAWS_DEG
        ]
    ways = [(yaw, pitch) for pitch in APPROACH_PITCHES_DEG for yaw in APPROACH_YAWS_DEG]
    return sorted(ways, key=lambda w: w != first)  # (stable)


def straight_in(
    kin: FR3Kinematics,
    workspace: Workspace,
    plan: GraspPlan,
    q: np.ndarray,
    T_base_tcp: np.ndarray,
    checker: CollisionChecker | None = None,
) -> bool:
    """Is the hand already behind the fruit on the approach axis, pointing along it (and turned
    about it as the plan's hand is), with a continuous straight path in (that the whole robot
    keeps clear of what ``checker`` blocks, as the guarded arm will check it), and the pull
    out from where that path ends?
    (Else it goes to the pre-grasp configuration first, whose paths :func:`plan_pick`
    checked.)"""
    d = plan.G - T_base_tcp[:3, 3]
    along = float(d @ plan.axis)
    off_line = np.linalg.norm(d - along * plan.axis)
    cos5 = np.cos(np.radians(5.0))
    # pointing along the axis, the fingers closing the way the plan has them (a turned hand)
    aligned = float(T_base_tcp[:3, 2] @ plan.axis) > cos5
    aligned = aligned and float(T_base_tcp[:3, 1] @ plan.T_grasp[:3, 1]) > cos5
    if not (aligned and off_line < ON_AXIS and along >= 0.1):
        return False
    if checker is not None and not checker.tcp_path_free(line(T_base_tcp, plan.T_grasp), q):
        return False  # farther out than the pre-grasp, the way in touches the tree
    try:
        q_grasp = check_linear_path(kin, workspace, q, plan.T_grasp)
        check_linear_path(kin, workspace, q_grasp, plan.T_detach)  # and out again from there
    except LimitError:
        return False  # e.g. a wrist singularity on the way: take the pre-grasp route
    return True
