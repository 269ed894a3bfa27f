"""Dependencies shared by the routers, as typed aliases.

All ``async`` and free of I/O and locks (attribute reads): FastAPI runs a plain ``def``
dependency in the thread pool, and an ``async`` route that uses these (``POST /stop``) must
never wait for a worker there."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException
from starlette.requests import HTTPConnection

from app.service.perception import PerceptionSnapshot
from app.service.runtime import NoCell, Runtime
from app.service.settings import Settings
from robot.cell import Cell


async def get_runtime(conn: HTTPConnection) -> Runtime:
    return conn.app.state.runtime


async def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.runtime.settings


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


async def get_cell(runtime: RuntimeDep) -> Cell:
    try:
        return runtime.require_cell()
    except NoCell as e:
        raise HTTPException(503, str(e)) from e


CellDep = Annotated[Cell, Depends(get_cell)]


async def get_snapshot(runtime: RuntimeDep) -> PerceptionSnapshot:
    """The newest perception result (frames, detections, fruits), or 503 saying why none."""
    if runtime.perception is None:
        raise HTTPException(503, "no cameras: this service runs without a cell")
    snap = runtime.perception.latest
    if snap is None:
        raise HTTPException(503, "no perception cycle has finished yet")
    return snap


SnapshotDep = Annotated[PerceptionSnapshot, Depends(get_snapshot)]
