"""FrankyArm.finish: an asynchronous motion waited for as a blocking one is (the carry runs
asynchronously while the next view is planned): a stop meanwhile halts and latches the cell
and raises, a motion that hangs is halted, a finished one returns."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from robot.arm.base import MotionStopped, MotionTimeout
from robot.kinematics import Q_HOME
from tests.fixtures.fake_franky import fake_cell

STEP = np.array([0.05, -0.05, 0.0, 0.05, 0.0, 0.05, 0.0])


def test_an_asynchronous_motion_finishes_at_its_target():
    cell = fake_cell(motion_s=0.05)
    t0 = time.monotonic()
    cell.arm.move_joints(Q_HOME + STEP, asynchronous=True)
    assert time.monotonic() - t0 < 0.04  # back before the motion ends
    cell.arm.finish()
    assert np.allclose(cell.arm.state().q, Q_HOME + STEP)


def test_a_stop_during_an_asynchronous_motion_halts_latches_and_raises_in_finish():
    cell = fake_cell(motion_s=0.3)  # (the stand-in's hold after the stop takes as long)
    robot = cell.arm.robot
    cell.arm.move_joints(Q_HOME + STEP, asynchronous=True)
    threading.Timer(0.05, cell.arm.stop, args=("operator stop",)).start()
    with pytest.raises(MotionStopped):
        cell.arm.finish()
    assert cell.latch.tripped and robot.stops == 1
    # the stop's hold was not commanded while this thread was joining the motion (franky
    # crashed the process so: a segfault in the test suite's e-stop test)
    assert robot.moved_while_joined == []
    assert np.allclose(cell.arm.state().q, Q_HOME)  # halted where it was, not at the target
    with pytest.raises(MotionStopped):  # and nothing moves until the operator releases it
        cell.arm.move_joints(Q_HOME - STEP)
    assert robot.commanded_while_latched == []


def test_a_motion_that_hangs_is_halted_by_finish():
    cell = fake_cell(motion_s=5.0)
    cell.arm.motion_timeout = 0.1
    cell.arm.move_joints(Q_HOME + STEP, asynchronous=True)
    with pytest.raises(MotionTimeout, match="did not finish within"):
        cell.arm.finish()
    assert cell.arm.robot.stops == 1 and not cell.latch.tripped  # halted, not an operator stop
