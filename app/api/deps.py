"""Dependencies shared by the routers, as typed aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException
from starlette.requests import HTTPConnection

from ..cell import Cell
from ..runtime import NoCell, Runtime
from ..settings import Settings


def get_runtime(conn: HTTPConnection) -> Runtime:
    return conn.app.state.runtime


def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.runtime.settings


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_cell(runtime: RuntimeDep) -> Cell:
    try:
        return runtime.require_cell()
    except NoCell as e:
        raise HTTPException(503, str(e)) from e


CellDep = Annotated[Cell, Depends(get_cell)]
