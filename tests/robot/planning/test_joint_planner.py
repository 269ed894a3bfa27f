"""The joint planner (OMPL RRT-Connect): narrow passages, its time bound, its errors, and that
every path it returns is free and within the limits (checked again here, independently)."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from robot.kinematics import Q_HOME
from robot.planning import joint_planner
from robot.planning.joint_planner import (
    JointPlanner,
    PlannerSettings,
    PlanningError,
    StateValidity,
)
from robot.planning.ompl_glue import Counted
from robot.safety import limits
from tests.fixtures.joint_boxes import JointBoxes, wall_with_window

SLACK_S = 0.05  # one search iteration and the call's own work, on a shared 2-core machine
WINDOW = {1: (0.8, 1.1), 3: (-2.6, -2.3)}  # 0.3 × 0.3 rad: 1 % of the wall's cross-section


def _across_the_wall() -> tuple[np.ndarray, np.ndarray]:
    start, goal = Q_HOME.copy(), Q_HOME.copy()
    start[0], goal[0] = -0.8, 0.8
    return start, goal


def _assert_free_and_in_limits(path: np.ndarray, boxes: JointBoxes) -> None:
    assert np.all(path >= limits.Q_MIN) and np.all(path <= limits.Q_MAX)
    for a, b in itertools.pairwise(path):
        assert boxes.segment_free(a, b), f"segment {a} → {b} crosses an obstacle"


def test_the_boxes_checker_is_itself_right():
    boxes = JointBoxes([(np.full(7, -0.1), np.full(7, 0.1))])
    assert not boxes.config_free(np.zeros(7)) and boxes.config_free(np.full(7, 0.2))
    assert not boxes.segment_free(np.full(7, -1.0), np.full(7, 1.0))  # through the middle
    corner = np.full(7, 0.2)
    corner[0] = -0.2
    assert boxes.segment_free(np.full(7, 0.2), corner + [0, 0, 0, 0, 0, 0, 0.5])


def test_a_narrow_passage_is_planned_through():
    boxes = wall_with_window(0, (-0.1, 0.1), WINDOW)
    assert isinstance(boxes, StateValidity)
    start, goal = _across_the_wall()
    assert not boxes.segment_free(start, goal), "the straight joint move must collide"
    planner = JointPlanner(boxes, PlannerSettings(solve_budget_s=2.0, total_budget_s=3.0))
    result = planner.plan(start, goal)
    path = result.waypoints
    assert not result.straight and len(path) >= 3
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    _assert_free_and_in_limits(path, boxes)
    # it went through the window: where the path crosses q1 = 0, joints 2 and 4 are in it
    for a, b in itertools.pairwise(path):
        if a[0] < 0 <= b[0]:
            q = a + (0 - a[0]) / (b[0] - a[0]) * (b - a)
            assert WINDOW[1][0] <= q[1] <= WINDOW[1][1]
            assert WINDOW[3][0] <= q[3] <= WINDOW[3][1]
            break
    else:
        pytest.fail("the path never crosses the wall")
    assert result.segment_checks > 0 and result.config_checks > 0
    assert result.total_s < 3.0 + SLACK_S


def test_a_clear_straight_move_is_returned_without_a_search():
    boxes = JointBoxes([])
    start, goal = _across_the_wall()
    result = JointPlanner(boxes).plan(start, goal)
    assert result.straight and result.waypoints.shape == (2, 7)
    assert result.solve_s == 0.0 and boxes.segments == 1


@pytest.mark.parametrize("budget", [0.05, 0.1])
def test_an_impossible_problem_fails_within_its_time_bound(budget):
    wall = wall_with_window(0, (-0.1, 0.1), {})  # no window: the goal cannot be reached
    start, goal = _across_the_wall()
    planner = JointPlanner(wall, PlannerSettings(solve_budget_s=budget, total_budget_s=budget))
    t0 = time.perf_counter()
    with pytest.raises(PlanningError, match="no path found within") as e:
        planner.plan(start, goal)
    elapsed = time.perf_counter() - t0
    assert e.value.reason == "no_solution"
    assert elapsed < budget + SLACK_S, f"{elapsed * 1e3:.0f} ms for a {budget * 1e3:.0f} ms bound"
    assert elapsed > 0.5 * budget  # it did search, it did not give up at once


def test_the_total_bound_holds_for_slow_checks():
    class Slow(JointBoxes):
        def segment_free(self, q0, q1):
            time.sleep(0.002)
            return super().segment_free(q0, q1)

    slow = Slow(wall_with_window(0, (-0.1, 0.1), WINDOW).boxes)
    start, goal = _across_the_wall()
    planner = JointPlanner(slow, PlannerSettings(solve_budget_s=0.08, total_budget_s=0.12))
    t0 = time.perf_counter()
    try:
        result = planner.plan(start, goal)
    except PlanningError as e:
        assert e.reason in ("no_solution", "timeout")
    else:
        _assert_free_and_in_limits(result.waypoints, slow)
    assert time.perf_counter() - t0 < 0.12 + SLACK_S + 0.02  # a few 2 ms checks past it


def test_start_or_goal_in_collision_or_out_of_limits_is_a_clear_error():
    boxes = JointBoxes([(np.full(7, -4.0), np.r_[-0.5, np.full(6, 4.0)])])  # q1 ≤ −0.5
    start, goal = _across_the_wall()
    planner = JointPlanner(boxes)
    with pytest.raises(PlanningError, match=r"start configuration .* is in collision") as e:
        planner.plan(start, goal)
    assert e.value.reason == "start_in_collision"
    with pytest.raises(PlanningError, match=r"goal configuration .* is in collision") as e:
        planner.plan(goal, start)
    assert e.value.reason == "goal_in_collision"
    beyond = Q_HOME.copy()
    beyond[5] = 4.55  # inside the FR3's system limit, beyond what franky-sim's arm reaches
    with pytest.raises(PlanningError, match=r"joint 6 target 4\.5500 rad is above") as e:
        planner.plan(Q_HOME, beyond)
    assert e.value.reason == "limits"


def test_an_arm_resting_a_hair_past_a_limit_is_planned_from_the_limit():
    """The start is where the arm is: a trial's arm stood at joint 6's upper limit and read
    4.5169 rad, just above it; its plan was refused. Past the slack it still is."""
    boxes = JointBoxes([])
    start, goal = _across_the_wall()
    start[5] = limits.Q_MAX[5] + 1e-4
    path = JointPlanner(boxes).plan(start, goal).waypoints
    assert path[0][5] == limits.Q_MAX[5] and np.all(path <= limits.Q_MAX)
    start[5] = limits.Q_MAX[5] + 2 * joint_planner.START_SLACK_RAD
    with pytest.raises(PlanningError, match=r"start configuration is refused: joint 6") as e:
        JointPlanner(boxes).plan(start, goal)
    assert e.value.reason == "limits"


def test_a_path_that_fails_the_final_check_is_never_returned(monkeypatch):
    """The simplifier's output is checked again: one through a wall (as a broken simplifier
    might return) falls back to the search's own path, which is free."""
    boxes = wall_with_window(0, (-0.1, 0.1), WINDOW)
    start, goal = _across_the_wall()
    planner = JointPlanner(boxes, PlannerSettings(solve_budget_s=2.0, total_budget_s=3.0))
    bad = np.stack([start, goal])
    monkeypatch.setattr(joint_planner, "waypoints_of", _first_call_returns(bad))
    result = planner.plan(start, goal)
    assert len(result.waypoints) > 2
    _assert_free_and_in_limits(result.waypoints, boxes)


def _first_call_returns(bad: np.ndarray):
    real, calls = joint_planner.waypoints_of, []

    def fake(path):
        calls.append(1)
        return bad if len(calls) == 1 else real(path)

    return fake


def test_an_error_inside_the_checker_is_raised_not_swallowed():
    class Broken(JointBoxes):
        def segment_free(self, q0, q1):
            raise RuntimeError("the octree is gone")

    start, goal = _across_the_wall()
    with pytest.raises(RuntimeError, match="the octree is gone"):
        JointPlanner(Broken([])).plan(start, goal)


def test_settings_are_checked():
    with pytest.raises(ValueError, match="unknown planner"):
        PlannerSettings(planner="PRM*")
    with pytest.raises(ValueError, match="within the total"):
        PlannerSettings(solve_budget_s=0.3, total_budget_s=0.2)


def test_the_greedy_shortcut_stops_at_its_deadline_and_keeps_the_rest():
    boxes = JointBoxes([])
    planner = JointPlanner(boxes)
    zigzag = np.array([Q_HOME + [0.1 * k, 0.05 * (-1) ** k, 0, 0, 0, 0, 0] for k in range(5)])
    counted = Counted(boxes.config_free, boxes.segment_free)
    np.testing.assert_array_equal(planner._greedy(zigzag, counted, deadline=0.0), zigzag)
    assert counted.segments == 0  # (nothing checked past the deadline)
    shortcut = planner._greedy(zigzag, counted)  # (no deadline: start to goal, nothing between)
    np.testing.assert_array_equal(shortcut, zigzag[[0, -1]])
