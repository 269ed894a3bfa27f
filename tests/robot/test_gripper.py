"""FrankyGripper against a real franky-sim server, with a fixed 30 mm block between the fingers
of the arm's home pose."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from robot.arm.franky import FrankyArm
from robot.franky_link import call_with_timeout
from robot.gripper.base import Gripper, GripperError, GripperStopped
from robot.gripper.franky import FrankyGripper
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.safety import limits
from tests.fixtures.franky_server import franky_sim_server

HOST = "127.0.0.58"
BLOCK_WIDTH = 0.030  # m, along the fingers' closing direction


@pytest.fixture(scope="module")
def rig() -> Iterator[tuple[FrankyGripper, FrankyArm]]:
    kin = FR3Kinematics()
    block_at = tuple(kin.fk(Q_HOME)[:3, 3])  # the TCP, between the fingertips, at home
    with (
        franky_sim_server(HOST, block_at=block_at),
        FrankyArm(HOST, kinematics=kin) as arm,
        FrankyGripper(HOST) as gripper,
    ):
        yield gripper, arm


@pytest.fixture
def gripper(rig) -> FrankyGripper:
    return rig[0]


def test_frankygripper_is_a_gripper(gripper):
    assert isinstance(gripper, Gripper) and gripper.is_connected
    assert gripper.state().max_width_m == pytest.approx(limits.HAND_MAX_WIDTH)


def test_open_and_move(gripper):
    assert gripper.open() > limits.HAND_MAX_WIDTH - 0.003
    assert gripper.move(0.05) == pytest.approx(0.05, abs=0.003)
    assert gripper.move(0.2) <= limits.HAND_MAX_WIDTH + 1e-6  # clipped, not refused
    assert gripper.width() > limits.HAND_MAX_WIDTH - 0.003


def test_grasp_on_a_block_holds_it(gripper):
    gripper.open()
    result = gripper.grasp()
    assert result.grasped
    assert result.width_m == pytest.approx(BLOCK_WIDTH, abs=0.002)
    assert (result.force_n, result.commanded_width_m) == (40.0, 0.0)


def test_stop_interrupts_a_move(gripper):
    gripper.open()
    raised: list[BaseException] = []

    def close_slowly():
        try:
            gripper.move(0.0, speed=0.01)
        except BaseException as e:
            raised.append(e)

    mover = threading.Thread(target=close_slowly)
    mover.start()
    time.sleep(0.15)  # franky-sim closes at ~90 mm/s even when asked for 10 mm/s
    gripper.stop()
    mover.join(1.0)
    assert not mover.is_alive() and isinstance(raised[0], GripperStopped)
    width = gripper.width()
    assert BLOCK_WIDTH + 0.01 < width < limits.HAND_MAX_WIDTH - 0.001  # it stopped on the way
    time.sleep(0.3)
    assert gripper.width() == pytest.approx(width, abs=0.001)  # and stays
    with pytest.raises(GripperStopped, match="refused: the cell is stopped"):
        gripper.open()  # latched: no command until the stop is released
    assert gripper.width() == pytest.approx(width, abs=0.001)
    assert gripper.latch.release("test")
    assert gripper.open() > limits.HAND_MAX_WIDTH - 0.003  # then it takes the next command


def test_a_command_out_of_time_is_stopped_and_the_hand_takes_the_next(gripper, monkeypatch):
    gripper.open()
    travel_s = limits.HAND_MAX_WIDTH / limits.HAND_MAX_SPEED
    monkeypatch.setattr("robot.gripper.franky.COMMAND_MARGIN_S", 0.1 - travel_s)  # 0.1 s allowed
    t0 = time.monotonic()
    with pytest.raises(GripperError, match=r"did not finish within 0\.1 s"):
        gripper.move(0.0)  # ~0.9 s of travel
    assert time.monotonic() - t0 < 2.0
    width = gripper.width()
    time.sleep(0.3)
    assert gripper.width() == pytest.approx(width, abs=0.001)  # stopped, not still closing
    monkeypatch.undo()
    # the next command must not wait for the one given up on (franky queues each command
    # behind the previous one's answer): bounded here so that a regression fails, not hangs
    opened = call_with_timeout(gripper.open, 10.0)
    assert opened > limits.HAND_MAX_WIDTH - 0.003


def test_a_command_interrupted_by_a_newer_one_is_answered(gripper):
    gripper.open()
    raised: list[BaseException] = []

    def close():
        try:
            gripper.move(0.0)
        except BaseException as e:
            raised.append(e)

    mover = threading.Thread(target=close)
    mover.start()
    time.sleep(0.15)
    assert call_with_timeout(lambda: gripper.move(0.06), 10.0) == pytest.approx(0.06, abs=0.003)
    mover.join(2.0)
    assert not mover.is_alive(), "the interrupted move was never answered"
    assert raised and isinstance(raised[0], GripperError), raised  # aborted, and said so
    assert call_with_timeout(gripper.open, 10.0) > limits.HAND_MAX_WIDTH - 0.003


def test_grasp_on_nothing_is_not_grasped_and_force_is_clipped(rig):
    gripper, arm = rig
    gripper.open()
    T_up = arm.state().T_base_tcp
    T_up[2, 3] += 0.1  # lift the open hand off the block
    arm.move_linear(T_up)
    assert arm.wait_settled()
    result = gripper.grasp(force=100.0)
    assert not result.grasped and result.width_m < 0.005
    assert result.force_n == limits.HAND_MAX_FORCE
    assert gripper.grasp(force=10.0).force_n == limits.HAND_MIN_FORCE
    gripper.open()


def test_bad_speed_is_refused(gripper):
    with pytest.raises(ValueError, match="speed"):
        gripper.move(0.05, speed=0.0)
    with pytest.raises(ValueError, match="finite"):
        gripper.move(float(np.nan))


def test_connection_error_names_the_host():
    with pytest.raises(GripperError, match=r"127\.0\.0\.59"):
        FrankyGripper("127.0.0.59").connect()


def test_an_opening_can_return_once_the_fingers_are_wide_enough(gripper):
    gripper.move(0.04)
    t0 = gripper.state().time_s
    reached = gripper.open(until_width=0.046)
    early = gripper.state().time_s - t0
    assert 0.046 <= reached < limits.HAND_MAX_WIDTH - 0.002  # it did not wait for the rest
    gripper.move(0.05)  # the next command waits for the opening, then runs
    assert gripper.width() == pytest.approx(0.05, abs=2e-3)
    assert early < 0.2, early  # from 40 mm at 0.05 m/s a finger: 0.06 s; the whole opening 0.4 s
