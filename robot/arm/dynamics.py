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


def joint_motion_time(q0: np.ndarray, q1: np.ndarray, dynamics_factor: float = 1.0) -> float:
    """About how long (s) franky's joint motion from rest at ``q0`` to rest at ``q1`` takes
    with :func:`apply_fr3_limits`'s limits at ``dynamics_factor``: the slowest joint's time at its
    velocity and acceleration limits (the joints are synchronised; jerk adds a little), to
    compare motions, not to time one."""
    v = dynamics_factor * np.minimum(
        fr3_limits()["joint_velocity_limit"], FRANKY_JOINT_VELOCITY_MAX
    )
    a = dynamics_factor * JOINT_ACCELERATION
    d = np.abs(np.asarray(q1, dtype=np.float64) - np.asarray(q0, dtype=np.float64))
    t = np.where(d > v**2 / a, d / v + v / a, 2.0 * np.sqrt(d / a))
    return float(t.max())
