"""``pickpoint bench planning``: how long the joint planner takes on the default cell's moves,
and how many validity checks it makes per second.

The problems are the harvest's first joint move, home → the pre-grasp of each fruit of the
scenario (``--scenario``, default ``default``; the pre-grasp from the harvest's own
:func:`app.harvest.planning.plan_pick` with the cell's keep-out zones), three ways:

- ``clear``: as the cell is (the trunk kept out): the straight move is tried first;
- ``blocked``: a branch (a 40 mm sphere) where the arm is half-way along the straight move,
  so the straight move collides and the planner must go round;
- ``narrow``: that branch inside a ring of ten more, 160 mm from it, one left out: the arm
  goes round through the gap or outside the ring.

Each problem is planned ``-n`` times (default 20; OMPL seeded with ``--seed``). Reported per
problem: success, planning time p50/p95/max (the whole call: checks, search, shortcutting,
final check), waypoints, and validity checks per second (calls of the checker, and the
configurations it evaluated, per second of time inside it), against the target p95 ≤ 150 ms.
A table on stdout, the figures as JSON, ``--plot OUT.png`` the per-problem times.

The checker is pluggable (``--checker``, a key of :data:`CHECKERS`): a factory of the cell's
kinematics, keep-out and the problem's obstacle spheres; the whole-robot collision checker
registers itself there when it lands.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from app.commands.bench.machine import machine
from app.harvest.layout import CellLayout
from app.harvest.planning import PlanError, plan_pick
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.planning.joint_planner import PLANNERS, JointPlanner, PlannerSettings, PlanningError
from robot.planning.joint_planner import StateValidity as Validity
from robot.planning.ompl_glue import seed_planner
from robot.planning.validity import SphereValidity
from robot.safety.clearance import shared_robot
from robot.safety.collision import CollisionChecker
from robot.safety.guarded import GUARD_BLOCKS
from robot.safety.keepout import KeepOut
from robot.safety.limits import Workspace
from robot.safety.world_model import RESOLUTION, WorldModel
from robot.sim.scenario import load_scenario
from robot.sim.world import generate_world

log = logging.getLogger(__name__)

TARGET_P95_MS = 150.0
BRANCH_RADIUS = 0.04  # m
RING_RADIUS = 0.16  # m from the branch to the ring's spheres
RING_COUNT = 10
DEFAULT_REPEATS = 20

CheckerFactory = Callable[[FR3Kinematics, KeepOut, np.ndarray, np.ndarray], Validity]


def whole_robot(
    kin: FR3Kinematics,
    keepout: KeepOut,
    centres: np.ndarray,
    radii: np.ndarray,
    *,
    continuous: bool = True,
) -> CollisionChecker:
    """The guard's own checker (every link, the hand; the keep-out zones as primitives) with
    each obstacle sphere filled with points at the world model's resolution, as a camera's
    obstacle points fill their cells; ``continuous``: its joint motions certified from graded
    samples (else at the fixed resolution, as before issue 19's speed-up)."""
    del kin  # (the checker's robot has its own kinematics)
    d = np.arange(-radii.max(initial=0.0), radii.max(initial=0.0) + 1e-9, RESOLUTION)
    grid = np.stack(np.meshgrid(d, d, d), axis=-1).reshape(-1, 3)
    points = [
        c + grid[np.linalg.norm(grid, axis=1) <= r] for c, r in zip(centres, radii, strict=True)
    ]
    rigid = np.concatenate(points) if points else None
    world = WorldModel(rigid=rigid, zones=keepout.zones, zone_margin=keepout.margin)
    return CollisionChecker(world, shared_robot(), blocking=GUARD_BLOCKS, continuous=continuous)


CHECKERS: dict[str, CheckerFactory] = {
    "spheres": lambda kin, keepout, centres, radii: SphereValidity(kin, keepout, centres, radii),
    "robot": whole_robot,
    "robot-fixed": lambda kin, keepout, c, r: whole_robot(kin, keepout, c, r, continuous=False),
}


@dataclass(frozen=True)
class Problem:
    name: str
    goal: np.ndarray  # (7,) rad; the start is Q_HOME
    centres: np.ndarray  # (M, 3) obstacle spheres, base frame, m
    radii: np.ndarray  # (M,) m


def cell_problems(scenario_name: str | None, kin: FR3Kinematics) -> tuple[KeepOut, list[Problem]]:
    """The cell's keep-out and its problems (module docstring)."""
    scenario = load_scenario(scenario_name or "default")
    keepout = KeepOut(CellLayout.from_scenario(scenario).keep_out, kin)
    clear = SphereValidity(kin, keepout)
    problems = []
    for fruit in generate_world(scenario).fruits:
        try:
            goal = plan_pick(kin, keepout, Workspace(), fruit.centre, Q_HOME).q_pregrasp
        except PlanError as e:
            log.warning("fruit %d has no pre-grasp (%s): left out", fruit.id, e)
            continue
        name = f"fruit {fruit.id}"
        problems.append(Problem(f"{name} clear", goal, np.zeros((0, 3)), np.zeros(0)))
        mid = Q_HOME + 0.5 * (goal - Q_HOME)
        ahead = clear.spheres(Q_HOME + 0.55 * (goal - Q_HOME))
        spheres = clear.spheres(mid)  # the first arm sphere that can hold a branch
        k = next((k for k, c in enumerate(spheres) if _fits(kin, keepout, c, goal)), None)
        if k is None:
            log.warning("%s: no branch fits on the straight move: left out", name)
            continue
        c = spheres[k]
        r = np.array([BRANCH_RADIUS])
        problems.append(Problem(f"{name} blocked", goal, c[None], r))
        ring = _ring(c, ahead[k] - c, kin, keepout, goal)
        centres = np.vstack([c[None], ring])
        problems.append(Problem(f"{name} narrow", goal, centres, np.full(len(centres), r[0])))
    return keepout, problems


def _ring(
    centre: np.ndarray,
    direction: np.ndarray,
    kin: FR3Kinematics,
    keepout: KeepOut,
    goal: np.ndarray,
) -> np.ndarray:
    """Spheres around ``centre`` in the plane across ``direction``, one left out; those that
    would touch the arm at the start or the goal are left out too (the problem stays valid)."""
    d = direction / (np.linalg.norm(direction) or 1.0)
    u = np.cross(d, [0.0, 0.0, 1.0])
    u = u / (np.linalg.norm(u) or 1.0)
    v = np.cross(d, u)
    angles = 2 * np.pi * np.arange(1, RING_COUNT) / RING_COUNT  # angle 0 is the gap
    out = []
    for a in angles:
        p = centre + RING_RADIUS * (np.cos(a) * u + np.sin(a) * v)
        if _fits(kin, keepout, p, goal):
            out.append(p)
    return np.array(out).reshape(-1, 3)


def _fits(kin: FR3Kinematics, keepout: KeepOut, centre: np.ndarray, goal: np.ndarray) -> bool:
    """Whether a branch at ``centre`` leaves the start and the goal free, for the spheres and
    for the whole robot (so that every checker gets the same problems, each one solvable)."""
    r = np.array([BRANCH_RADIUS])
    checks = (
        SphereValidity(kin, keepout, centre[None], BRANCH_RADIUS),
        whole_robot(kin, keepout, centre[None], r),
    )
    return all(c.config_free(Q_HOME) and c.config_free(goal) for c in checks)


def bench_planning(args: argparse.Namespace) -> dict:
    repeats = DEFAULT_REPEATS if args.n == 1000 else args.n  # the shared default is for sampling
    kin = FR3Kinematics()
    keepout, problems = cell_problems(args.scenario, kin)
    factory = CHECKERS[args.checker]
    settings = PlannerSettings(planner=args.planner)
    seed_planner(args.seed)
    rows, all_ms = [], []
    for problem in problems:
        validity = factory(kin, keepout, problem.centres, problem.radii)
        row, ms = _run(problem, validity, settings, repeats)
        rows.append(row)
        all_ms += ms
        _progress(
            f"{problem.name}: {row['success']}/{repeats}, p50 {row['p50_ms']} ms, "
            f"p95 {row['p95_ms']} ms"
        )
    searched = [r for r in rows if not r["straight_free"]]
    ms = np.asarray(all_ms) if all_ms else np.zeros(1)
    result = {
        "benchmark": "planning",
        "machine": machine(),
        "scenario": args.scenario or "default",
        "checker": args.checker,
        "planner": settings.planner,
        "solve_budget_ms": settings.solve_budget_s * 1e3,
        "total_budget_ms": settings.total_budget_s * 1e3,
        "repeats": repeats,
        "target_p95_ms": TARGET_P95_MS,
        "problems": rows,
        "overall": {
            "plans": len(all_ms),
            "success_rate": round(sum(r["success"] for r in rows) / (repeats * len(rows)), 3),
            "p50_ms": round(float(np.median(ms)), 1),
            "p95_ms": round(float(np.percentile(ms, 95)), 1),
            "worst_problem_p95_ms": max(r["p95_ms"] for r in rows),
            "validity_calls_per_s": _median(r["validity_calls_per_s"] for r in searched),
            "configs_per_s": _median(r["configs_per_s"] for r in searched),
        },
    }
    result["meets_target"] = bool(result["overall"]["worst_problem_p95_ms"] <= TARGET_P95_MS)
    _table(result)
    if args.plot:
        plot(result, args.plot)
        _progress(f"plot in {args.plot}")
    return result


class _Timed:
    """The checker, its calls counted and timed (failed plans included)."""

    def __init__(self, validity: Validity):
        self.validity, self.calls, self.seconds = validity, 0, 0.0

    def config_free(self, q: np.ndarray) -> bool:
        t0 = time.perf_counter()
        try:
            return self.validity.config_free(q)
        finally:
            self.calls += 1
            self.seconds += time.perf_counter() - t0

    def segment_free(self, q0: np.ndarray, q1: np.ndarray) -> bool:
        t0 = time.perf_counter()
        try:
            return self.validity.segment_free(q0, q1)
        finally:
            self.calls += 1
            self.seconds += time.perf_counter() - t0


def _run(
    problem: Problem, validity: Validity, settings: PlannerSettings, repeats: int
) -> tuple[dict, list[float]]:
    straight_free = bool(validity.segment_free(Q_HOME, problem.goal))
    timed = _Timed(validity)
    planner = JointPlanner(timed, settings)
    ms, waypoints, lengths, failures, rejected = [], [], [], Counter(), 0
    configs_before = getattr(validity, "configs_checked", None)
    forget = getattr(validity, "forget", lambda: None)  # (each plan from a cold cache)
    for _ in range(repeats):
        forget()
        try:
            path = planner.plan(Q_HOME, problem.goal)
        except PlanningError as e:
            failures[e.reason] += 1
            continue
        ms.append(path.total_s * 1e3)
        waypoints.append(len(path.waypoints))
        lengths.append(path.length_rad)
        rejected += path.shortcut_rejected
    configs = None if configs_before is None else validity.configs_checked - configs_before
    t = np.asarray(ms) if ms else np.full(1, np.nan)
    per_s = timed.seconds or float("nan")
    return {
        "problem": problem.name,
        "obstacles": len(problem.centres),
        "straight_free": straight_free,
        "success": len(ms),
        "failures": dict(failures),
        "ompl_shortcut_rejected": rejected,
        "p50_ms": round(float(np.median(t)), 1),
        "p95_ms": round(float(np.percentile(t, 95)), 1),
        "max_ms": round(float(np.max(t)), 1),
        "waypoints_median": statistics.median(waypoints) if waypoints else None,
        "length_rad_median": round(statistics.median(lengths), 2) if lengths else None,
        "validity_calls_per_s": round(timed.calls / per_s) if timed.seconds else None,
        "configs_per_s": round(configs / per_s) if configs and timed.seconds else None,
    }, ms


def _median(values: Iterable[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return round(statistics.median(v)) if v else None


def plot(result: dict, path: str) -> None:
    """Per problem, the planning time's p50 and p95 (bars), the target marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["problems"]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(7, 0.45 * len(rows)), 4))
    ax.bar(x - 0.2, [r["p50_ms"] for r in rows], 0.4, label="p50")
    ax.bar(x + 0.2, [r["p95_ms"] for r in rows], 0.4, label="p95")
    ax.axhline(TARGET_P95_MS, color="k", ls="--", lw=0.8, label="target p95 150 ms")
    ax.set_xticks(x, [r["problem"] for r in rows], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("planning time, ms")
    ax.set_title(
        f"pickpoint bench planning ({result['planner']}, {result['checker']}) on "
        f"{result['machine']}",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _progress(text: str) -> None:
    print(f"bench planning: {text}", file=sys.stderr, flush=True)


def _table(result: dict) -> None:
    print(
        f"joint planning, home → pre-grasp, {result['planner']} with the {result['checker']} "
        f"checker, {result['repeats']} plans each, on {result['machine']} "
        f"(target p95 ≤ {TARGET_P95_MS:.0f} ms)"
    )
    head = f"{'problem':<18}{'straight':>9}{'ok':>5}{'p50 ms':>8}{'p95 ms':>8}{'max ms':>8}"
    print(f"{head}{'wps':>5}{'calls/s':>9}{'configs/s':>11}")
    for r in result["problems"]:
        straight = "free" if r["straight_free"] else "blocked"
        print(
            f"{r['problem']:<18}{straight:>9}{r['success']:>5}{r['p50_ms']:>8.1f}"
            f"{r['p95_ms']:>8.1f}{r['max_ms']:>8.1f}{r['waypoints_median'] or 0:>5}"
            f"{r['validity_calls_per_s'] or 0:>9}{r['configs_per_s'] or 0:>11}"
        )
    o = result["overall"]
    print(
        f"all: {o['plans']} plans, success {o['success_rate']:.1%}, p50 {o['p50_ms']} ms, "
        f"p95 {o['p95_ms']} ms, worst problem's p95 {o['worst_problem_p95_ms']} ms: target "
        f"{'met' if result['meets_target'] else 'MISSED'}",
        flush=True,
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options only this benchmark reads (``pickpoint bench`` registers them)."""
    p.add_argument(
        "--checker",
        choices=sorted(CHECKERS),
        default="spheres",
        help="planning: the validity checker",
    )
    p.add_argument(
        "--planner", choices=sorted(PLANNERS), default="RRTConnect", help="planning: OMPL's planner"
    )
