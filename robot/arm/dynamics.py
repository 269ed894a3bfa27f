"""The FR3's own motion limits for franky's trajectory generator.

franky-control 2.0 starts every robot with the Panda's limits: joint velocities
[2.175 ×4, 2.61 ×3] rad/s where the FR3 allows :data:`robot.safety.limits.DQ_MAX`
([2.62 ×4, 5.26, 4.18, 5.26]), and a Cartesian 1.7 m/s, 13 m/s², 6500 m/s³ where the FR3 allows
3.0 m/s but only 9 m/s² and 4500 m/s³ (facts.md, Franka's "control parameters"). So its joint
motions were slower than the FR3 can go (the wrist by half), and its Cartesian ones at a
dynamics factor above 0.69 asked for more acceleration than the FR3 allows.
:func:`apply_fr3_limits` gives franky the FR3's, each with :data:`LIMIT_MARGIN` to spare (a
trajectory planned at a limit reaches it; libfranka refuses a command beyond it). franky's
joint accelerations and jerks, Franka's for both arms, are left as they are.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from robot.safety import limits

log = logging.getLogger(__name__)

LIMIT_MARGIN = 0.95  # of each FR3 limit that franky may plan up to


def fr3_limits() -> dict[str, np.ndarray | float]:
    """franky's limit attribute → the value :func:`apply_fr3_limits` sets."""
    m = LIMIT_MARGIN
    return {
        "joint_velocity_limit": m * limits.DQ_MAX,
        "translation_velocity_limit": m * limits.CARTESIAN_MAX_VELOCITY,
        "translation_acceleration_limit": m * limits.CARTESIAN_MAX_ACCELERATION,
        "translation_jerk_limit": m * limits.CARTESIAN_MAX_JERK,
        "rotation_velocity_limit": m * limits.CARTESIAN_MAX_ROTATION_VELOCITY,
    }


def apply_fr3_limits(robot: Any) -> None:
    """Set ``robot``'s (a ``franky.Robot``, not moving) limits to :func:`fr3_limits`."""
    for name, value in fr3_limits().items():
        getattr(robot, name).set(value)
    log.info(
        "franky plans with the FR3's limits (%.0f %%): joints %s rad/s",
        100 * LIMIT_MARGIN,
        np.round(robot.joint_velocity_limit.get(), 2).tolist(),
    )


# franky's joint accelerations (rad/s²), Franka's for the FR3 as for the Panda
JOINT_ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])


def joint_motion_time(q0: np.ndarray, q1: np.ndarray, dynamics_factor: float = 1.0) -> float:
    """About how long (s) franky's joint motion from rest at ``q0`` to rest at ``q1`` takes
    with :func:`apply_fr3_limits` at ``dynamics_factor``: the slowest joint's time at its
    velocity and acceleration limits (the joints are synchronised; jerk adds a little), to
    compare motions, not to time one."""
    v = dynamics_factor * fr3_limits()["joint_velocity_limit"]
    a = dynamics_factor * JOINT_ACCELERATION
    d = np.abs(np.asarray(q1, dtype=np.float64) - np.asarray(q0, dtype=np.float64))
    t = np.where(d > v**2 / a, d / v + v / a, 2.0 * np.sqrt(d / a))
    return float(t.max())
