"""A stand-in for franky-control's ``Robot`` and ``Gripper`` that runs in memory, for tests that
race the stop against motions thousands of times (the real rig takes seconds per motion).

:func:`fake_cell` builds a real :class:`robot.cell.Cell` whose real :class:`robot.arm.FrankyArm`
and :class:`robot.gripper.FrankyGripper` drive these stand-ins, so the latch, the epochs and the
error translation under test are the production code. Every motion handed to the robot is
recorded with whether the cell's stop was latched at that instant (``FakeRobot.moves``).
"""

from __future__ import annotations

import threading
import time
import types
from types import SimpleNamespace

import numpy as np

from app.harvest.controller import HarvestController
from app.harvest.states import State
from robot.kinematics import Q_HOME, Q_PARK


class _Error(Exception):
    pass


class NetworkException(_Error):
    pass


class ControlException(_Error):
    pass


class _Duration:
    def __init__(self, ms: float):
        self.ms = ms

    def to_sec(self) -> float:
        return self.ms / 1e3


class JointMotion:
    def __init__(self, target, relative_dynamics_factor=1.0):
        self.target = np.asarray(target, float)


class JointVelocityMotion:
    def __init__(self, velocity, duration=None):
        self.target = None  # a hold: the stop's own zero-velocity command


class CartesianMotion:
    def __init__(self, affine, reference, relative_dynamics_factor=1.0):
        self.target = None


FRANKY = types.SimpleNamespace(
    Exception=_Error,
    NetworkException=NetworkException,
    ControlException=ControlException,
    JointMotion=JointMotion,
    JointVelocityMotion=JointVelocityMotion,
    CartesianMotion=CartesianMotion,
    Affine=lambda T: T,
    ReferenceType=SimpleNamespace(Absolute="absolute"),
    Duration=_Duration,
)


class FakeRobot:
    """Motions take ``motion_s`` of wall time; ``stop()`` ends the one running where it is."""

    def __init__(self, latch, motion_s: float = 0.002):
        self.latch, self.motion_s = latch, motion_s
        self.q = Q_HOME.copy()
        self.moves: list[tuple] = []  # (latched when commanded, motion, thread)
        self.stops = 0
        self._done_at = 0.0
        self._goal: np.ndarray | None = None
        self._cond = threading.Condition()
        self.relative_dynamics_factor = 1.0
        self.has_errors = False

    def move(self, motion, asynchronous=False):
        with self._cond:
            self.moves.append((self.latch._tripped, motion, threading.current_thread().name))
            self._goal, self._done_at = motion.target, time.monotonic() + self.motion_s

    def join_motion(self, timeout=None):
        end = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while (left := self._done_at - time.monotonic()) > 0:
                if end is not None and time.monotonic() > end:
                    return False
                self._cond.wait(left if end is None else min(left, end - time.monotonic()))
            if self._goal is not None:
                self.q, self._goal = self._goal.copy(), None
            return True

    def stop(self):
        with self._cond:
            self.stops += 1
            self._goal, self._done_at = None, 0.0  # halted where it is
            self._cond.notify_all()

    @property
    def is_in_control(self) -> bool:
        return time.monotonic() < self._done_at

    @property
    def state(self):
        return SimpleNamespace(
            q=self.q.copy(), dq=np.zeros(7), time=_Duration(time.monotonic() * 1e3)
        )

    def recover_from_errors(self) -> bool:
        return True

    @property
    def commanded_while_latched(self) -> list:
        """Motions (not the stop's own hold) handed over while the stop was latched."""
        return [m for latched, m, _ in self.moves if latched and m.target is not None]


class _Future:
    def __init__(self, s: float):
        self._at = time.monotonic() + s

    def wait(self, timeout):
        left = self._at - time.monotonic()
        if left > timeout:
            time.sleep(timeout)
            return False
        time.sleep(max(left, 0.0))
        return True

    def get(self):
        return True


class FakeHand:
    def __init__(self, latch, command_s: float = 0.002):
        self.latch, self.command_s = latch, command_s
        self.width, self.commands, self.stops = 0.08, [], 0

    def _start(self, width):
        self.commands.append(self.latch._tripped)
        self.width = width
        return _Future(self.command_s)

    def move_async(self, width, speed):
        return self._start(width)

    def open_async(self, speed):
        return self._start(0.08)

    def grasp_async(self, width, speed, force, epsilon_inner=0.005, epsilon_outer=0.08):
        return self._start(0.07)

    def stop(self):
        self.stops += 1
        return True

    @property
    def state(self):
        return SimpleNamespace(
            width=self.width,
            max_width=0.08,
            is_grasped=False,
            temperature=30.0,
            time=_Duration(time.monotonic() * 1e3),
        )


def fake_cell(motion_s: float = 0.002):
    """A :class:`robot.cell.Cell` on in-memory stand-ins (no cameras); its arm's robot is
    ``cell.arm.robot``, its hand's ``cell.gripper._gripper``."""
    from robot.arm import FrankyArm
    from robot.cell import Cell
    from robot.gripper import FrankyGripper
    from robot.safety.estop import StopLatch

    latch = StopLatch()
    arm = FrankyArm("stand-in", latch=latch)
    gripper = FrankyGripper("stand-in", latch=latch)
    arm._franky, arm._robot = FRANKY, FakeRobot(latch, motion_s)  # as connect() sets them
    gripper._franky, gripper._gripper = FRANKY, FakeHand(latch)
    return Cell(arm, gripper, {}, calibration=None)


STEP = np.array([0.02, -0.01, 0.0, 0.02, 0.0, 0.01, 0.0])


class _Scripted(HarvestController):
    """The real controller (states, stop, operator, attempts) with phases that only move the
    stand-in arm and hand: two motions and four state changes per attempt."""

    def scan(self):
        self.arm.move_joints(Q_PARK)
        return [np.array([0.5, 0.0, 0.5]), np.array([0.5, 0.1, 0.5])]

    def _look(self, target, method, side_view, mark):
        self._step(State.OBSERVING)
        self.arm.move_joints(Q_HOME + STEP)
        self._step(State.PERCEIVING)
        surface = SimpleNamespace(p_base=np.asarray(target), ray_base=np.array([1.0, 0, 0]))
        return SimpleNamespace(observation=None, eih=SimpleNamespace(surface=surface)), 1

    def _plan(self, G, seen):
        return None

    def _approach(self, plan):
        self.arm.move_joints(Q_HOME - STEP)

    def _grasp(self, plan):
        return self.gripper.grasp().width_m

    def _detach(self, plan):
        self.arm.move_joints(Q_HOME)

    def _place(self):
        self.gripper.open()

    def _back_off(self, plan):
        self.arm.move_joints(Q_HOME)


class Centre:
    def locate(self, observation):
        return SimpleNamespace(g=np.array([0.5, 0.0, 0.5]))


def scripted_controller(cell, on_event):
    """A :class:`_Scripted` controller on ``cell`` with one method, ``centre``."""
    from app.harvest.layout import CellLayout

    layout = CellLayout(np.array([0.3, -0.4]), 0.14, ())
    return _Scripted(
        cell, detector=None, localisers={"centre": Centre()}, layout=layout, on_event=on_event
    )
