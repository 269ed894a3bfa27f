"""The FR3's own motion limits for franky's trajectory generator, and how long its joint
motions take.

franky-control 2.0 plans with the Panda's limits, which are also the most it accepts (``max``
of each limit): joint velocities [2.175 ×4, 2.61 ×3] rad/s, below the FR3's
:data:`robot.safety.limits.DQ_MAX` ([2.62 ×4, 5.26, 4.18, 5.26]), so joint motions cannot be
made faster there; but a Cartesian 1.7 m/s, 13 m/s², 6500 m/s³, where the FR3 allows 3.0 m/s
and only 9 m/s² and 4500 m/s³ (facts.md, Franka's "control parameters"), so a Cartesian motion
at a dynamics factor above 0.69 asked for more acceleration than the FR3 allows.
:func:`apply_fr3_limits` gives franky, for each limit, the FR3's with :data:`LIMIT_MARGIN` to
spare (a trajectory planned at a limit reaches it; libfranka refuses a command beyond it), or
franky's most where that is lower.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from robot.safety import limits

log = logging.getLogger(__name__)

LIMIT_MARGIN = 0.95  # of each FR3 limit that franky may plan up to
FRANKY_JOINT_VELOCITY_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])  # rad/s


def fr3_limits() -> dict[str, np.ndarray | float]:
    """franky's limit attribute → the FR3's limit with the margin (before franky's cap)."""
    m = LIMIT_MARGIN
    return {
        "joint_velocity_limit": m * limits.DQ_MAX,
        "translation_velocity_limit": m * limits.CARTESIAN_MAX_VELOCITY,
        "translation_acceleration_limit": m * limits.CARTESIAN_MAX_ACCELERATION,
        "translation_jerk_limit": m * limits.CARTESIAN_MAX_JERK,
        "rotation_velocity_limit": m * limits.CARTESIAN_MAX_ROTATION_VELOCITY,
    }


def apply_fr3_limits(robot: Any) -> dict[str, np.ndarray | float]:
    """Set ``robot``'s (a ``franky.Robot``, not moving) limits to :func:`fr3_limits`, each
    capped at franky's ``max``; returns what was set."""
    applied = {}
    for name, value in fr3_limits().items():
        limit = getattr(robot, name)
        capped = np.minimum(value, limit.max)
        limit.set(capped if np.ndim(capped) else float(capped))
        applied[name] = limit.get()
    log.info(
        "franky plans with the FR3's limits (%.0f %%, franky's most where lower): joints %s "
        "rad/s, Cartesian %.2f m/s, %.2f m/s², %.0f m/s³",
        100 * LIMIT_MARGIN,
        np.round(applied["joint_velocity_limit"], 3).tolist(),
        applied["translation_velocity_limit"],
        applied["translation_acceleration_limit"],
        applied["translation_jerk_limit"],
    )
    return applied


# franky's joint accelerations (rad/s²), Franka's for the FR3 as for the Panda
JOINT_ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
# franky's joint jerks (rad/s³): its defaults, which apply_fr3_limits leaves as they are
JOINT_JERK = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])


def joint_limits(dynamics_factor: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joint velocity, acceleration and jerk limits (7,) franky plans a joint motion with
    at ``dynamics_factor`` (each scaled by it), with :func:`apply_fr3_limits`'s limits."""
    v = np.minimum(fr3_limits()["joint_velocity_limit"], FRANKY_JOINT_VELOCITY_MAX)
    return dynamics_factor * v, dynamics_factor * JOINT_ACCELERATION, dynamics_factor * JOINT_JERK


def joint_motion_time(q0: np.ndarray, q1: np.ndarray, dynamics_factor: float = 1.0) -> float:
    """About how long (s) franky's joint motion from rest at ``q0`` to rest at ``q1`` takes
    with :func:`apply_fr3_limits`'s limits at ``dynamics_factor``: the slowest joint's time at its
    velocity and acceleration limits (the joints are synchronised; jerk adds a little), to
    compare motions, not to time one."""
    v, a, _ = joint_limits(dynamics_factor)
    d = np.abs(np.asarray(q1, dtype=np.float64) - np.asarray(q0, dtype=np.float64))
    t = np.where(d > v**2 / a, d / v + v / a, 2.0 * np.sqrt(d / a))
    return float(t.max())


PATH_TOLERANCE = 0.001  # m: how far the robot may be from the polyline commanded_path returns


def joint_trajectory(q0: np.ndarray, q1: np.ndarray, dynamics_factor: float) -> Any:
    """franky's joint motion from rest at ``q0`` to rest at ``q1`` at ``dynamics_factor``, as
    its trajectory generator (Ruckig, time-synchronised) computes it: a ``ruckig.Trajectory``
    (``duration``, ``at_time(t)`` → position, velocity, acceleration)."""
    from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

    v, a, j = joint_limits(limits.check_dynamics_factor(dynamics_factor))
    inp = InputParameter(7)
    inp.current_position = np.asarray(q0, dtype=np.float64).tolist()
    inp.target_position = np.asarray(q1, dtype=np.float64).tolist()
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = v.tolist(), a.tolist(), j.tolist()
    inp.synchronization = Synchronization.Time
    trajectory = Trajectory(7)
    result = Ruckig(7).calculate(inp, trajectory)
    if result not in (Result.Working, Result.Finished):
        raise ValueError(f"no trajectory from {inp.current_position} to {inp.target_position}")
    return trajectory


def commanded_path(
    q0: np.ndarray,
    q1: np.ndarray,
    dynamics_factor: float,
    lever: np.ndarray,
    tolerance: float = PATH_TOLERANCE,
) -> np.ndarray:
    """The path franky's joint motion from rest at ``q0`` to rest at ``q1`` takes, as a
    polyline ``(K, 7)`` (``q0`` first, ``q1`` last) that no point of the robot strays more than
    ``tolerance`` from.

    franky's trajectory generator (Ruckig) synchronises the joints in time, not in phase, so
    the path is not the straight line from ``q0`` to ``q1``: on the moves between home and the
    views it bows 4–7 mm away from it (``tests/bench/joint_path_deviation.py``). This is that
    trajectory, computed as franky does (the same limits, :func:`apply_fr3_limits`'s, each
    scaled by ``dynamics_factor``; it follows what franky commands within 0.05 mrad, median),
    sampled every ``h`` of its time. Between two samples a joint whose acceleration never
    exceeds ``a_i`` strays at most ``a_i h² / 8`` from the straight line through them, and a
    point of the robot at most ``r_i`` (``lever``, m) from joint ``i``'s origin moves at most
    ``r_i`` times a joint's error, so ``h`` is taken with ``Σ r_i a_i h² / 8 ≤ tolerance``.
    """
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    if np.array_equal(q0, q1):
        return np.stack([q0, q1])
    trajectory = joint_trajectory(q0, q1, dynamics_factor)
    _, a, _ = joint_limits(dynamics_factor)
    h = np.sqrt(8.0 * tolerance / float(np.asarray(lever) @ a))
    n = max(1, int(np.ceil(trajectory.duration / h)))
    ts = np.linspace(0.0, trajectory.duration, n + 1)
    path = np.array([trajectory.at_time(float(t))[0] for t in ts])
    path[0], path[-1] = q0, q1
    return path
