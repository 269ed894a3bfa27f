"""``move_joint_path`` on the real rig process (franky-sim's FR3 behind ``pickpoint sim``): it
passes through every waypoint to the last, and a stop during it halts the arm and latches.

The waypoints keep every link on the robot's side of the tree (the arm turned towards −y, no
link beyond x = 0.40 m), so nothing in the orchard is touched; the arm goes home at the end.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from robot.arm.base import MotionStopped
from robot.arm.franky import FrankyArm
from robot.kinematics import Q_HOME, Q_PARK

WAYPOINTS = np.stack(
    [
        Q_PARK + [0.4, 0.3, 0.0, 0.4, 0.0, -0.3, 0.6],
        Q_PARK + [0.0, -0.3, 0.0, -0.2, 0.0, 0.3, -0.6],
        Q_PARK + [0.5, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0],
    ]
)
# rad: franky's trajectory stops at each waypoint, and franky-sim's arm tracks it within
# ~0.02 rad (robot.arm.base: a motion ends with up to 0.02 rad still to settle; seen 0.0104
# here). Skipping a waypoint (straight from the one before to the one after) misses it by
# 0.6 rad.
PASSED_WITHIN = 0.03


@pytest.fixture(scope="module")
def arm(rig) -> Iterator[FrankyArm]:
    with FrankyArm(rig.robot_host) as a:
        a.move_joints(Q_PARK)
        assert a.wait_settled(timeout=10)
        yield a
        a.latch.release("test teardown")
        a.move_joints(Q_PARK)
        a.move_joints(Q_HOME)
        a.wait_settled(timeout=10)


class _Recorder:
    """Samples the arm's q every 5 ms in a thread while the block runs."""

    def __init__(self, arm: FrankyArm):
        self.arm, self.q, self.t = arm, [], []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            s = self.arm.state()
            self.q.append(s.q)
            self.t.append(s.time_s)
            time.sleep(0.005)

    def __enter__(self) -> _Recorder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2)


def test_the_arm_reaches_the_last_waypoint_through_the_others(arm):
    with _Recorder(arm) as rec:
        commanded = arm.move_joint_path(WAYPOINTS)
        assert arm.wait_settled(timeout=10)
    np.testing.assert_array_equal(commanded, WAYPOINTS)
    assert np.max(np.abs(arm.state().q - WAYPOINTS[-1])) < 2e-3
    qs = np.array(rec.q)
    closest = []
    for w in WAYPOINTS:
        error = np.max(np.abs(qs - w), axis=1)
        assert error.min() < PASSED_WITHIN, f"the arm never came within {error.min():.3f} rad"
        closest.append(int(np.argmin(error)))
    assert closest == sorted(closest), "the waypoints were not passed in order"
    # and it went the whole way round, not across: its joint-space path is as long as the
    # waypoints' polyline (and much longer than the straight line to the last one)
    travelled = np.linalg.norm(np.diff(qs, axis=0), axis=1).sum()
    polyline = np.linalg.norm(np.diff(np.vstack([Q_PARK, WAYPOINTS]), axis=0), axis=1).sum()
    assert travelled > 0.95 * polyline > 2 * np.linalg.norm(WAYPOINTS[-1] - Q_PARK)


def test_a_stop_during_the_path_halts_the_arm_and_latches(arm):
    arm.move_joints(Q_PARK)
    assert arm.wait_settled(timeout=10)
    arm.move_joint_path(WAYPOINTS, asynchronous=True)
    deadline = time.monotonic() + 5
    while np.max(np.abs(arm.state().dq)) < 0.2:  # well under way on the first segment
        assert time.monotonic() < deadline, "the arm did not start moving"
        time.sleep(0.005)
    arm.stop("test")
    with pytest.raises(MotionStopped):
        arm.wait()
    deadline = time.monotonic() + 2
    while np.max(np.abs((s := arm.state()).dq)) >= 0.01:
        assert time.monotonic() < deadline, "the arm did not stop"
        time.sleep(0.005)
    q_stopped = s.q
    assert np.max(np.abs(q_stopped - WAYPOINTS[0])) > 0.05, "it stopped short of waypoint 1"
    with pytest.raises(MotionStopped, match="refused: the cell is stopped"):
        arm.move_joint_path(WAYPOINTS)
    time.sleep(0.5)
    assert np.max(np.abs(arm.state().q - q_stopped)) < 2e-3, "it moved after the stop"
    assert arm.latch.tripped
    assert arm.latch.release("test")
    arm.move_joint_path(WAYPOINTS[-1:])  # released: it moves again
    assert arm.wait_settled(timeout=10)
    assert np.max(np.abs(arm.state().q - WAYPOINTS[-1])) < 2e-3
