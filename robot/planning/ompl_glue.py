"""What the joint planner (:mod:`robot.planning.joint_planner`) needs of OMPL's Python
bindings beyond their classes: joint positions in and out of OMPL's states, a motion validator
that asks a ``segment_free(q0, q1)``, and OMPL's seed."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import util as ou

from robot.safety.limits import N_JOINTS


class SegmentValidator(ob.MotionValidator):
    """OMPL's motion validator: a straight segment is free when ``segment_free`` says so."""

    def __init__(self, si: Any, segment_free: Callable[[np.ndarray, np.ndarray], bool]):
        super().__init__(si)
        self.segment_free = segment_free

    def checkMotion(self, s1: Any, s2: Any) -> bool:  # OMPL's name
        return self.segment_free(q_of(s1), q_of(s2))


def seed_planner(seed: int) -> None:
    """Seed OMPL's random numbers (once per process, before the first plan, for repeatable
    benchmarks)."""
    ou.RNG.setSeed(int(seed))


def q_of(state: Any) -> np.ndarray:
    """The joint positions (7,), rad, of an OMPL real-vector state."""
    return np.fromiter((state[i] for i in range(N_JOINTS)), np.float64, N_JOINTS)


def state_of(space: Any, q: np.ndarray) -> Any:
    """A new state of ``space`` holding ``q``."""
    state = space.allocState()
    for i in range(N_JOINTS):
        state[i] = float(q[i])
    return state


def waypoints_of(path: Any) -> np.ndarray:
    """An OMPL geometric path's states, (n, 7), rad."""
    return np.stack([q_of(path.getState(k)) for k in range(path.getStateCount())])
