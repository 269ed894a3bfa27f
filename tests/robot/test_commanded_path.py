"""``robot.arm.dynamics.commanded_path``: the path franky's joint motion takes (Ruckig's,
time-synchronised), as the polyline the guard checks instead of the straight line."""

from __future__ import annotations

import numpy as np
import pytest

from robot.arm.dynamics import PATH_TOLERANCE, commanded_path, joint_trajectory
from robot.kinematics import Q_HOME
from robot.safety.clearance import shared_robot
from robot.safety.limits import LimitError

MOVE = np.array([0.9, -0.3, 0.4, 0.5, -0.6, 0.4, 2.0])  # joints at different shares of their limits


def chord_gap(path: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """The largest joint distance (rad) of ``path``'s points from the chord ``q0 → q1``."""
    d = q1 - q0
    s = np.clip(((path - q0) @ d) / (d @ d), 0.0, 1.0)
    return float(np.abs(path - (q0 + s[:, None] * d)).max())


@pytest.mark.parametrize("factor", [0.25, 1.0])
def test_no_point_of_the_robot_strays_from_the_polyline_by_more_than_the_tolerance(factor):
    lever = shared_robot().lever
    q0, q1 = Q_HOME, Q_HOME + MOVE
    path = commanded_path(q0, q1, factor, lever)
    np.testing.assert_array_equal(path[0], q0)
    np.testing.assert_array_equal(path[-1], q1)
    trajectory = joint_trajectory(q0, q1, factor)
    ts = np.linspace(0.0, trajectory.duration, len(path))
    worst = 0.0
    for t in np.linspace(0.0, trajectory.duration, 40 * len(path)):
        k = min(int(np.searchsorted(ts, t, side="right")) - 1, len(path) - 2)
        u = (t - ts[k]) / (ts[k + 1] - ts[k])
        on_polyline = path[k] + u * (path[k + 1] - path[k])
        worst = max(worst, float(lever @ np.abs(trajectory.at_time(float(t))[0] - on_polyline)))
    assert worst <= PATH_TOLERANCE
    assert worst > 0.1 * PATH_TOLERANCE  # (not a polyline far finer than it need be)


def test_the_path_bows_away_from_the_straight_line():
    q0, q1 = Q_HOME, Q_HOME + MOVE
    path = commanded_path(q0, q1, 0.25, shared_robot().lever)
    assert chord_gap(path, q0, q1) > 0.005  # rad: what the chord check missed


def test_no_motion_is_its_two_ends_and_a_bad_factor_is_refused():
    path = commanded_path(Q_HOME, Q_HOME.copy(), 0.5, shared_robot().lever)
    assert path.shape == (2, 7)
    with pytest.raises(LimitError, match="dynamics factor"):
        commanded_path(Q_HOME, Q_HOME + MOVE, 1.5, shared_robot().lever)
