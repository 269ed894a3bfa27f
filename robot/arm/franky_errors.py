"""franky's exceptions as the arm's errors (:mod:`robot.arm.base`).

A lost link is :class:`ArmConnectionError`; a ``ControlException`` is :class:`MotionStopped`
when a stop preempted the motion, else a reflex (a collision, a limit violation, …): then
``recover_from_errors()`` is called once, so the arm takes the next command, and
:class:`ReflexError` says whether that worked; any other franky error is :class:`ArmError`.
And the hold after a stop (:func:`hold_still`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from robot.arm.base import ArmConnectionError, ArmError, MotionRefused, MotionStopped, ReflexError
from robot.franky_link import franky_errors, is_network_error
from robot.safety import limits

log = logging.getLogger(__name__)

STOP_HOLD_MS = 50  # ms of zero joint velocity commanded after robot.stop()


@contextmanager
def arm_errors(
    f: Any, host: str, action: str, robot: Any, stopped: Callable[[], bool]
) -> Iterator[None]:
    """Translate what franky (module ``f``) raises while ``action`` on the robot at ``host``;
    ``stopped()`` says whether a stop came since the motion was commanded."""
    try:
        yield
    except f.NetworkException as e:
        raise ArmConnectionError(f"lost the FR3 at {host} while {action}: {e}") from e
    except f.ControlException as e:
        if stopped():
            raise MotionStopped(f"{action} was stopped by stop()") from e
        raise reflex(robot, action, e) from e
    except franky_errors(f) as e:
        raise ArmError(f"{action} failed on the FR3 at {host}: {e}") from e
    except RuntimeError as e:
        if not is_network_error(e):
            raise
        raise ArmConnectionError(f"lost the FR3 at {host} while {action}: {e}") from e


def reflex(robot: Any, action: str, e: BaseException) -> ReflexError:
    """The :class:`ReflexError` of ``action``, after one automatic error recovery."""
    try:
        errors = str(robot.state.last_motion_errors)
    except Exception:  # the state itself may be what failed
        errors = "unknown"
    try:
        recovered = bool(robot.recover_from_errors())
    except Exception as rec:
        log.error("automatic error recovery failed: %s", rec)
        recovered = False
    message = (
        f"{action} aborted by the robot: {e} (errors: {errors}); automatic recovery "
        f"{'succeeded' if recovered else 'failed'}"
    )
    log.error("%s", message)
    return ReflexError(message, recovered=recovered)


def checked_factor(factor: float) -> float:
    """franky's relative dynamics factor, refused (:class:`MotionRefused`) outside (0, 1]."""
    try:
        return limits.check_dynamics_factor(factor)
    except limits.LimitError as e:
        raise MotionRefused(str(e)) from e


def hold_still(f: Any, robot: Any) -> None:
    """After ``robot.stop()``: wait (at most :data:`STOP_HOLD_MS`) for the preempted motion to
    end, then command zero joint velocity for :data:`STOP_HOLD_MS` so the arm holds there."""
    deadline = time.monotonic() + STOP_HOLD_MS / 1e3
    while robot.is_in_control and time.monotonic() < deadline:
        time.sleep(0.0005)
    for attempt in range(2):  # the first move() may deliver the preempted motion's error
        hold = f.JointVelocityMotion(np.zeros(limits.N_JOINTS), duration=f.Duration(STOP_HOLD_MS))
        try:
            robot.move(hold, asynchronous=True)
            robot.join_motion(1.0)
            break
        except franky_errors(f) as e:
            if attempt:
                log.warning("the zero-velocity hold after stop() failed: %s", e)
