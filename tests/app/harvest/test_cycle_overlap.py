"""The harvest cycle's overlaps: the fixed camera's frame of the tree taken at the bin while
the arm settles and lets go, reused by the next look only while it still shows the tree as it
is (the arm where it was, no scan since)."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np

from app.harvest.config import HarvestConfig
from robot.kinematics import Q_HOME, FR3Kinematics
from tests.fixtures.phases import stand_in_phases


class _Cell:
    """Captures count, each from the thread it ran on; the hand holds a fruit."""

    kinematics = FR3Kinematics()

    def __init__(self):
        self.captures: list[str] = []
        self.gripper = SimpleNamespace(width=lambda: 0.068, open=lambda until_width=None: 0.08)

    def capture(self, *, cameras=("fix", "eih"), **_):
        self.captures.append(threading.current_thread().name)
        name = threading.current_thread().name
        return {c: SimpleNamespace(n=len(self.captures), thread=name) for c in cameras}


class _Arm:
    def __init__(self):
        self.q = Q_HOME.copy()
        self.settles: list[float] = []
        self.calls: list[str] = []
        self.checker = SimpleNamespace(hold=lambda *a, **k: None)

    def state(self):
        return SimpleNamespace(q=self.q.copy())

    def move_to_pose(self, T, *, asynchronous=False, **kw):
        self.calls.append("carry (asynchronous)" if asynchronous else "carry")
        return self.q + 0.01  # the joint target commanded

    def finish(self):
        self.calls.append("finish")

    def wait_settled(self, tolerance_rad=1e-3, timeout=3.0, **kw):
        self.settles.append(tolerance_rad)
        return True


def _phases(config=None):
    cell, arm = _Cell(), _Arm()
    phases = stand_in_phases(cell, arm, config=config)
    return phases, cell, arm


def test_the_frame_taken_at_the_bin_is_the_next_looks_and_taken_off_the_main_thread():
    phases, cell, arm = _phases(HarvestConfig(release_settle_rad=0.015))
    phases.place()
    assert arm.settles == [0.015]  # the release waits for the setting's rest
    seen = phases._tree_now()
    assert len(cell.captures) == 1 and cell.captures[0].startswith("tree-frame")
    assert seen.tree.n == 1 and np.allclose(seen.tree_q, arm.q)
    again = phases._tree_now()  # used once: the next look captures afresh
    assert len(cell.captures) == 2 and again.tree.n == 2


def test_a_moved_arm_or_a_scan_makes_the_next_look_capture_again():
    phases, cell, arm = _phases()
    phases.place()
    arm.q = arm.q + 0.1  # the arm went elsewhere (a scan, home): the arm may be in view
    seen = phases._tree_now()
    assert seen.tree.n == 2 and cell.captures[1] == threading.current_thread().name
    assert np.allclose(seen.tree_q, arm.q)
    phases.place()
    phases.forget_tree()  # a scan: the fruit may have been put back
    fresh = phases._tree_now().tree
    assert fresh.thread == threading.current_thread().name and len(cell.captures) >= 3


def test_the_next_fruits_first_view_is_planned_during_the_carry_from_the_bin():
    phases, _, arm = _phases()
    targets = [np.array([0.5, -0.1, 0.6]), np.array([0.5, 0.1, 0.6])]
    planned = []

    def views(target, side_view):
        def plan(q):
            arm.calls.append("plan the next view")
            planned.append((target, q))
            return SimpleNamespace(q=q, approach=(0.0, 0.0))

        return [plan]

    phases._views = views
    phases.scanned(SimpleNamespace(), targets)
    phases.target = targets[0]
    phases.place()
    assert arm.calls == ["carry (asynchronous)", "plan the next view", "finish"]
    ((target, q_from),) = planned
    assert np.allclose(target, targets[1]) and np.allclose(q_from, Q_HOME + 0.01)  # the bin's
    assert phases.next_view[0] is targets[1]
    phases.target = targets[1]  # the last fruit: there is no next one to plan
    phases.place()
    assert phases.next_view is None and len(planned) == 1
