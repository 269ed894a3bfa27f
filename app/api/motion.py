"""``POST /stop`` and ``POST /home`` (operator). The harvest controller takes them over through
:meth:`app.runtime.Runtime.stop_arm` and :meth:`~app.runtime.Runtime.home_arm`."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from robot.arm import ArmConnectionError, ArmError

from ..runtime import Busy
from .auth import OPERATOR_ERRORS, Operator
from .deps import CellDep, RuntimeDep
from .schemas import Homed, Stopped, problem

router = APIRouter(tags=["motion"], dependencies=[Operator], responses=OPERATOR_ERRORS)

ERRORS = {
    409: problem("refused (busy, limits), stopped or failed; the message says which"),
    503: problem("no cell, or the robot cannot be reached"),
}


def _http(e: ArmError) -> HTTPException:
    """The arm's refusals and failures: 409, except a lost connection (503)."""
    return HTTPException(503 if isinstance(e, ArmConnectionError) else 409, str(e))


@router.post("/stop", response_model=Stopped, responses=ERRORS)
def stop(runtime: RuntimeDep, _cell: CellDep) -> Stopped:
    """Stop the arm at once and hold it where it is (and the harvest job, once there is one)."""
    try:
        runtime.stop_arm()
    except ArmError as e:
        raise _http(e) from e
    return Stopped(stopped=True)


@router.post("/home", response_model=Homed, responses=ERRORS)
def home(runtime: RuntimeDep, _cell: CellDep) -> Homed:
    """Move the arm to the home configuration (``PICKPOINT_HOME_Q``; on the simulated rig by
    default its starting configuration, clear of the tree) and wait for it to settle."""
    try:
        return Homed(**runtime.home_arm())
    except Busy as e:
        raise HTTPException(409, str(e)) from e
    except ArmError as e:
        raise _http(e) from e
