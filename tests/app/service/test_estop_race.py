"""The latched stop against everything that moves, raced thousands of times: the real
FrankyArm, FrankyGripper, GuardedArm and HarvestController on in-memory stand-ins for franky
(tests/fixtures/fake_franky.py). Whatever the timing: no motion is commanded while the stop is
latched, no TransitionError, every attempt started is published, and a stopped job waits for
the operator."""

from __future__ import annotations

import random
import sys
import threading
import time

import numpy as np
import pytest

from app.harvest.states import Outcome, State
from robot.arm.base import MotionStopped, MotionTimeout
from robot.gripper.base import GripperStopped
from robot.kinematics import Q_HOME
from robot.safety.guarded import GuardedArm
from robot.safety.keepout import KeepOut
from tests.fixtures.fake_franky import fake_cell, scripted_controller

STEP = np.array([0.02, -0.01, 0.0, 0.02, 0.0, 0.01, 0.0])


@pytest.fixture(autouse=True)
def _switch_often():
    """Threads switch every 0.1 ms instead of 5: more interleavings per second of the race,
    and the stop thread is not kept waiting for the interpreter lock behind the movers."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    yield
    sys.setswitchinterval(old)


def test_a_motion_after_a_stop_is_refused_until_released():
    cell = fake_cell()
    cell.stop("test")
    with pytest.raises(MotionStopped, match="refused: the cell is stopped"):
        cell.arm.move_joints(Q_HOME + STEP)
    with pytest.raises(GripperStopped, match="refused"):
        cell.gripper.open()
    assert cell.arm.robot.commanded_while_latched == [] and cell.latch.refused == 2
    assert cell.latch.release("home")
    cell.arm.move_joints(Q_HOME + STEP)
    assert np.allclose(cell.arm.state().q, Q_HOME + STEP)


def test_a_stop_during_the_keepout_check_refuses_the_motion(monkeypatch):
    """The check takes tens of ms on the cell: a stop that comes meanwhile must still win."""
    cell = fake_cell()
    keepout = KeepOut((), cell.kinematics)
    guarded = GuardedArm(cell.arm, keepout)

    def slow_check(q0, q1, *a, **kw):
        cell.stop("during the check")  # the operator presses stop while the path is checked

    monkeypatch.setattr(keepout, "check_joint_path", slow_check)
    with pytest.raises(MotionStopped):
        guarded.move_joints(Q_HOME + STEP)
    assert [m for _, m, _ in cell.arm.robot.moves if m.target is not None] == []
    assert np.allclose(cell.arm.state().q, Q_HOME)


def test_a_thousand_stops_against_arm_and_hand_commands_from_threads():
    cell = fake_cell(motion_s=0.0005)
    robot, hand = cell.arm.robot, cell.gripper._gripper
    done = threading.Event()
    errors: list[BaseException] = []

    def mover(k: int) -> None:
        rng = random.Random(k)
        while not done.is_set():
            try:
                if rng.random() < 0.8:
                    cell.arm.move_joints(Q_HOME + rng.uniform(-1, 1) * STEP)
                else:
                    cell.gripper.move(rng.uniform(0.0, 0.08))
            except (MotionStopped, GripperStopped):
                pass
            except BaseException as e:
                errors.append(e)
                return

    movers = [threading.Thread(target=mover, args=(k,)) for k in range(3)]
    for t in movers:
        t.start()
    rng = random.Random(0)
    for _ in range(1000):
        cell.stop("race")
        time.sleep(rng.uniform(0, 0.0005))
        cell.latch.release("race")
        time.sleep(rng.uniform(0, 0.001))
    done.set()
    for t in movers:
        t.join(5)
    assert not errors, errors
    assert cell.latch.trips == 1000 and cell.latch.refused > 0
    assert len(robot.moves) > 1000  # the motions did run between the stops
    assert robot.commanded_while_latched == []
    assert not any(hand.commands)  # no hand command while latched either


def _until(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.0002)


def test_a_stop_before_the_job_reaches_the_arm_holds():
    """POST /stop after the 202 but before the job thread starts: the job waits stopped."""
    cell = fake_cell()
    events: list = []
    ctl = scripted_controller(cell, lambda kind, data: events.append((kind, data)))
    ctl.stop()
    job = threading.Thread(target=ctl.harvest, args=("centre",))
    job.start()
    time.sleep(0.3)
    assert job.is_alive() and ctl.state is State.STOPPED
    assert [m for _, m, _ in cell.arm.robot.moves if m.target is not None] == []
    ctl.cancel()
    job.join(5)
    assert not job.is_alive() and ctl.state is State.IDLE and not cell.latch.tripped


def test_a_thousand_stops_during_jobs_never_lose_a_stop_nor_an_attempt():
    cell = fake_cell(motion_s=0.0003)
    robot = cell.arm.robot
    events: list = []
    ctl = scripted_controller(cell, lambda kind, data: events.append((kind, data)))
    failures: list[BaseException] = []
    rng = random.Random(1)
    stops = 0

    def run_job():
        try:
            ctl.harvest("centre")
        except BaseException as e:  # a TransitionError would land here
            failures.append(e)

    while stops < 1000:
        job = threading.Thread(target=run_job)
        job.start()
        while job.is_alive() and stops < 1000:
            if stops % 10 == 0:  # now and then, let an attempt end before the next stop
                n = len(events)
                _until(
                    lambda n=n, j=job: (
                        any(k == "attempt" for k, _ in events[n:]) or not j.is_alive()
                    )
                )
            time.sleep(rng.random() * rng.choice([0.001, 0.005, 0.02]))  # stop anywhere in it
            ctl.stop()
            stops += 1
            n_moves = len(robot.moves)
            time.sleep(rng.uniform(0, 0.001))
            _until(lambda j=job: ctl.state is State.STOPPED or not j.is_alive())
            assert robot.moves[n_moves:] == []  # nothing commanded after the stop
            if rng.random() < 0.1:
                ctl.cancel()
            elif rng.random() < 0.1:
                ctl.home()
            else:
                ctl.resume()
        job.join(10)
        assert not job.is_alive()
        if cell.latch.tripped:  # the last stop came as the job ended: the operator resets it
            ctl.home()
    assert not failures, failures
    assert robot.commanded_while_latched == []
    started = [d["key"] for k, d in events if k == "attempt_started"]
    ended = [d["key"] for k, d in events if k == "attempt"]
    assert started == ended and len(started) > 20  # each attempt published, once, in order
    outcomes = {d["outcome"] for k, d in events if k == "attempt"}
    assert str(Outcome.STOPPED) in outcomes and str(Outcome.PICKED) in outcomes


def test_stops_in_a_burst_share_one_halt_but_none_after_a_release(tmp_path):
    from app.service.runtime import Runtime
    from tests.fixtures.service import make_settings

    runtime = Runtime(make_settings(tmp_path), cell=fake_cell(motion_s=0.2))
    robot = runtime.cell.arm.robot
    runtime.cell.arm.move_joints(Q_HOME + STEP, asynchronous=True)  # a motion under way
    first = runtime.trip_stop()
    second = runtime.trip_stop()  # while the first halt holds: the same halt answers
    assert second[1] is first[1] and not first[1].done()
    first[0].result(5), first[1].result(5), second[1].result(5)
    assert robot.stops >= 1 and runtime.cell.latch.tripped
    runtime.cell.latch.release("test")
    stops = robot.stops
    third = runtime.trip_stop()  # after a release a motion may have started: a halt of its own
    assert third[1] is not first[1]
    third[1].result(5)
    assert robot.stops == stops + 1
    runtime._halts.shutdown()


def test_a_home_that_fails_leaves_a_state_the_next_home_can_leave():
    """Found by schemathesis on the rig: a /home whose motion failed left the state "homing",
    and the next /home was a TransitionError (500)."""
    cell = fake_cell()
    ctl = scripted_controller(cell, lambda kind, data: None)
    real_move = cell.arm.move_joints

    def failing(*a, **kw):
        raise MotionTimeout("the joint motion did not finish (blocked?); stopped")

    cell.arm.move_joints = failing
    with pytest.raises(MotionTimeout):
        ctl.home()
    assert ctl.state is State.FAULT
    cell.arm.move_joints = real_move
    assert ctl.home()["settled"] and ctl.state is State.IDLE
    cell.arm.move_joints = lambda *a, **kw: cell.stop("during home") or real_move(*a, **kw)
    with pytest.raises(MotionStopped):
        ctl.home()
    assert ctl.state is State.STOPPED
