"""``POST /stop`` and ``POST /home`` (operator). The harvest controller takes them over through
:meth:`app.runtime.Runtime.stop_arm` and :meth:`~app.runtime.Runtime.home_arm`."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from robot.arm import ArmConnectionError, ArmError, MotionRefused

from ..runtime import Busy
from .auth import Operator
from .deps import CellDep, RuntimeDep
from .schemas import Homed, Stopped

router = APIRouter(tags=["motion"], dependencies=[Operator])

ERRORS = {409: {"description": "refused, stopped or failed; the message says which"}}


def _http(e: ArmError) -> HTTPException:
    if isinstance(e, ArmConnectionError):
        return HTTPException(503, str(e))
    if isinstance(e, MotionRefused):
        return HTTPException(422, str(e))
    return HTTPException(409, str(e))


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
    """Move the arm to the home joint configuration; returns when it is there."""
    try:
        return Homed(q_target=runtime.home_arm())
    except Busy as e:
        raise HTTPException(409, str(e)) from e
    except ArmError as e:
        raise _http(e) from e
