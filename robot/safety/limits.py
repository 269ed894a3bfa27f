"""The FR3's limits and the cell's workspace, in one place.

Numbers from Franka's FR3 documentation ("control parameters"), copied in
``../shared/reference/facts.md``. Every motion the project commands passes
:func:`check_joint_target` (and, for Cartesian targets, :meth:`Workspace.check`) first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_JOINTS = 7

# The "system" limits of facts.md, which the FR3's URDF carries.
SYSTEM_Q_MIN = np.array([-2.9007, -1.8361, -2.9007, -3.0770, -2.8763, 0.4398, -3.0508])
SYSTEM_Q_MAX = np.array([2.9007, 1.8361, 2.9007, -0.1169, 2.8763, 4.6216, 3.0508])
# The joint ranges the arm actually reaches: the FR3 model that franky-sim drives (its
# assets/fr3.xml) stops every joint inside the system limits, joint 6 at 4.5169 rad instead of
# 4.6216. A target between the two was accepted and then not reached (the arm camera looked
# 5° off its viewpoint). Every check and IK use these, the tighter of the two.
Q_MIN = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
Q_MAX = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
DQ_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])  # rad/s

CARTESIAN_MAX_VELOCITY = 3.0  # m/s
CARTESIAN_MAX_ACCELERATION = 9.0  # m/s²
CARTESIAN_MAX_JERK = 4500.0  # m/s³
CARTESIAN_MAX_ROTATION_VELOCITY = 2.5  # rad/s

# Franka Hand
HAND_MAX_WIDTH = 0.080  # m, both fingers together
HAND_MIN_FORCE = 30.0  # N, continuous grasp force
HAND_MAX_FORCE = 70.0  # N
HAND_MAX_SPEED = 0.05  # m/s per finger

# Geometry used by the reach check: shoulder (joint 2 axis) height and the flange's maximum
# distance from it (Franka's datasheet reach, 855 mm, is measured to the flange).
SHOULDER = np.array([0.0, 0.0, 0.333])
MAX_REACH = 0.855  # m, shoulder → flange

# The speed factor the project drives the arm at unless told otherwise (franky's
# relative dynamics factor, 0 < f ≤ 1, scales velocity, acceleration and jerk limits).
DEFAULT_DYNAMICS_FACTOR = 0.25


class LimitError(ValueError):
    """A motion target violates a joint limit or the workspace; nothing was moved."""


def check_joint_target(q: np.ndarray, *, margin: float = 0.0) -> np.ndarray:
    """Return ``q`` as a float array if it is within the joint limits, else raise.

    Args:
        q: seven joint positions, radians.
        margin: radians kept clear of each limit.
    Raises:
        LimitError: naming the first joint out of range, its value and the limit.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (N_JOINTS,):
        raise LimitError(f"a joint target needs {N_JOINTS} values, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise LimitError(f"joint target has non-finite values: {q.tolist()}")
    for i in range(N_JOINTS):
        lo, hi = Q_MIN[i] + margin, Q_MAX[i] - margin
        if q[i] < lo:
            raise LimitError(
                f"joint {i + 1} target {q[i]:.4f} rad is below its lower limit {lo:.4f} rad"
            )
        if q[i] > hi:
            raise LimitError(
                f"joint {i + 1} target {q[i]:.4f} rad is above its upper limit {hi:.4f} rad"
            )
    return q


def check_dynamics_factor(factor: float) -> float:
    """franky's relative dynamics factor must lie in (0, 1]."""
    if not (0.0 < factor <= 1.0):
        raise LimitError(f"dynamics factor must be in (0, 1], got {factor}")
    return float(factor)


@dataclass(frozen=True)
class Workspace:
    """Where the TCP may be sent: a box in the base frame and the arm's reach.

    Attributes:
        lower, upper: corners of the allowed TCP box, metres, base frame.
        max_reach: largest shoulder → flange distance, metres.
        min_reach: smallest shoulder → flange distance (keeps the hand off the base), metres.
    """

    lower: tuple[float, float, float] = (-0.9, -0.9, 0.02)
    upper: tuple[float, float, float] = (0.9, 0.9, 1.3)
    max_reach: float = MAX_REACH
    min_reach: float = 0.20

    def check(self, T_base_tcp: np.ndarray, T_flange_tcp: np.ndarray) -> None:
        """Raise :class:`LimitError` naming the limit if the TCP pose is outside the workspace."""
        T = np.asarray(T_base_tcp, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise LimitError("Cartesian target must be a finite 4×4 transform")
        p = T[:3, 3]
        for axis, name in enumerate("xyz"):
            if p[axis] < self.lower[axis]:
                raise LimitError(
                    f"TCP target {name} = {p[axis]:.3f} m is below the workspace's lower bound "
                    f"{self.lower[axis]:.3f} m"
                )
            if p[axis] > self.upper[axis]:
                raise LimitError(
                    f"TCP target {name} = {p[axis]:.3f} m is above the workspace's upper bound "
                    f"{self.upper[axis]:.3f} m"
                )
        flange = (T @ np.linalg.inv(T_flange_tcp))[:3, 3]
        r = float(np.linalg.norm(flange - SHOULDER))
        if r > self.max_reach:
            raise LimitError(
                f"target is out of reach: flange {r:.3f} m from the shoulder, beyond the FR3's "
                f"reach of {self.max_reach:.3f} m"
            )
        if r < self.min_reach:
            raise LimitError(
                f"target is too close to the base: flange {r:.3f} m from the shoulder, under "
                f"{self.min_reach:.3f} m"
            )
