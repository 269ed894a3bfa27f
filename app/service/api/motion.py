"""``POST /stop`` and ``POST /home`` (operator). The harvest controller takes them over through
:meth:`app.service.runtime.Runtime.trip_stop` and :meth:`~app.service.runtime.Runtime.home_arm`.

``/stop`` is an ``async`` route with ``async`` dependencies: it latches the cell's stop on the
event loop itself, so no busy thread pool, database or long request can delay it, and answers
once the arm's motion is preempted (the halt runs on the runtime's own halt threads; the
zero-velocity hold after it, 50 ms, goes on after the answer and ends with ``arm.stopped``).
The stop holds until ``/home`` (or resume or cancel of a stopped job) resets it.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException

from app.service.api.auth import OPERATOR_ERRORS, Operator
from app.service.api.deps import CellDep, RuntimeDep
from app.service.api.schemas import Homed, Stopped, problem
from app.service.runtime import Busy, NoCell
from robot.arm.base import ArmConnectionError, ArmError
from robot.safety.limits import LimitError

router = APIRouter(tags=["motion"], dependencies=[Operator], responses=OPERATOR_ERRORS)

ERRORS = {
    409: problem("refused (busy, limits), stopped or failed; the message says which"),
    503: problem("no cell, or the robot cannot be reached"),
}


def _http(e: ArmError) -> HTTPException:
    """The arm's refusals and failures: 409, except a lost connection (503)."""
    return HTTPException(503 if isinstance(e, ArmConnectionError) else 409, str(e))


@router.post("/stop", response_model=Stopped, responses=ERRORS)
async def stop(runtime: RuntimeDep) -> Stopped:
    """Stop the arm at once and hold it where it is, and the harvest job if one runs. The stop
    is latched: nothing moves until ``POST /home`` (or resume or cancel of the stopped job)."""
    try:
        preempted, _held = runtime.trip_stop()
    except NoCell as e:
        raise HTTPException(503, str(e)) from e
    try:
        await asyncio.wrap_future(preempted)  # the hold goes on: "arm.stopped" tells its end
    except ArmError as e:
        detail = f"the stop is latched, but halting failed: {e}"
        raise HTTPException(503 if isinstance(e, ArmConnectionError) else 409, detail) from e
    return Stopped(stopped=True)


@router.post("/home", response_model=Homed, responses=ERRORS)
def home(runtime: RuntimeDep, _cell: CellDep) -> Homed:
    """Reset a stop and move the arm to the home configuration (``PICKPOINT_HOME_Q``; on the
    simulated rig by default its starting configuration, clear of the tree) through the
    keep-out, limit and workspace checks, and wait for it to settle."""
    try:
        return Homed(**runtime.home_arm())
    except (Busy, LimitError) as e:  # LimitError: a keep-out refusal; nothing moved
        raise HTTPException(409, str(e)) from e
    except ArmError as e:
        raise _http(e) from e
