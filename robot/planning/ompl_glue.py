"""What the joint planner (:mod:`robot.planning.joint_planner`) needs of OMPL's Python
bindings beyond their classes: joint positions in and out of OMPL's states, a motion validator
that asks a ``segment_free(q0, q1)``, the checker's calls counted with what they raised inside
OMPL's callbacks kept, and OMPL's seed."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import util as ou

from robot.safety.limits import N_JOINTS

ConfigFree = Callable[[np.ndarray], bool]
SegmentFree = Callable[[np.ndarray, np.ndarray], bool]


class Counted:
    """A checker's two methods, counted and timed; an exception inside OMPL's callbacks is kept
    (and the state treated as not free) and raised again by :meth:`raise_kept` once OMPL
    returns (an exception must not cross OMPL's C++)."""

    def __init__(self, config_free: ConfigFree, segment_free: SegmentFree):
        self._config_free, self._segment_free = config_free, segment_free
        self.configs = self.segments = 0
        self.seconds = 0.0
        self.error: BaseException | None = None

    def config_free(self, q: np.ndarray) -> bool:
        self.configs += 1
        return self._call(self._config_free, q)

    def segment_free(self, q0: np.ndarray, q1: np.ndarray) -> bool:
        self.segments += 1
        return self._call(self._segment_free, q0, q1)

    def _call(self, fn: Callable[..., bool], *args: np.ndarray) -> bool:
        t0 = time.perf_counter()
        try:
            return bool(fn(*args))
        except Exception as e:
            self.error = self.error or e
            return False
        finally:
            self.seconds += time.perf_counter() - t0

    def raise_kept(self) -> None:
        if self.error is not None:
            raise self.error


class SegmentValidator(ob.MotionValidator):
    """OMPL's motion validator: a straight segment is free when ``segment_free`` says so."""

    def __init__(self, si: Any, segment_free: SegmentFree):
        super().__init__(si)
        self.segment_free = segment_free

    def checkMotion(self, s1: Any, s2: Any) -> bool:  # OMPL's name
        return self.segment_free(q_of(s1), q_of(s2))


def seed_planner(seed: int) -> None:
    """Seed OMPL's random numbers with ``seed`` ≥ 0 (OMPL's seeds start at 1: it gets
    ``seed + 1``); once per process, before the first plan, for repeatable benchmarks."""
    ou.RNG.setSeed(int(seed) + 1)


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
