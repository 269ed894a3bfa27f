"""The farm: ``GET /farm/cells`` (every cell in the shared store, for the dashboard's farm
page), and the farm-wide queries' shared parts: the ``?cell=`` filter and the refusal of query
parameters a route does not know (a typo such as ``?cel=a`` must not silently answer for the
whole farm)."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.routing import APIRoute
from pydantic import BaseModel, Field
from starlette.requests import Request

from app.service.api.auth import VIEWER_ERRORS, Viewer
from app.service.api.deps import RuntimeDep
from app.service.api.schemas import problem
from app.service.store.farm import OFFLINE_AFTER_S, farm_cells, is_known, known_cells

CELL_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"  # settings.CELL_ID_PATTERN


async def known_query(request: Request) -> None:
    """422 for a query parameter the route does not declare, naming it and the ones it has."""
    route = request.scope.get("route")
    if not isinstance(route, APIRoute):
        return
    allowed, todo = set(), [route.dependant]
    while todo:  # the route's parameters and its dependencies' (e.g. CellFilter's cell)
        d = todo.pop()
        allowed |= {p.alias for p in d.query_params}
        todo += d.dependencies
    unknown = sorted(set(request.query_params) - allowed)
    if unknown:
        raise HTTPException(
            422,
            f"unknown query parameter(s) {', '.join(unknown)}; this route takes: "
            f"{', '.join(sorted(allowed)) or 'none'}",
        )


KnownQuery = Depends(known_query)
UNKNOWN = {422: problem("a query parameter is unknown or invalid")}
NO_CELL_FOUND = {404: problem("no such cell in the store")}


def cell_param(
    runtime: RuntimeDep,
    cell: Annotated[
        str | None,
        Query(pattern=CELL_PATTERN, description="one cell's (PICKPOINT_CELL_ID); none: all"),
    ] = None,
) -> str | None:
    """The ``?cell=`` filter: a cell the store knows (404 naming the known ones otherwise)."""
    if cell is None or is_known(runtime.store, cell):
        return cell
    cells = known_cells(runtime.store)
    raise HTTPException(
        404, f"no cell {cell!r} in the store; cells: {', '.join(cells) or 'none yet'}"
    )


CellFilter = Annotated[str | None, Depends(cell_param)]

router = APIRouter(
    prefix="/farm", tags=["farm"], dependencies=[Viewer, KnownQuery], responses=VIEWER_ERRORS
)


class MqttStatusOut(BaseModel):
    state: str = Field(description="online or offline, as the cell's retained status says")
    reason: str | None = Field(description="offline: shutdown (stopped) or lost (last will)")
    time: float | None = Field(description="when the cell wrote it, unix s")
    harvest: str | None = Field(description="the harvest state it announced coming online")


class CellOut(BaseModel):
    cell: str
    url: str | None = Field(description="the cell's dashboard (its PICKPOINT_CELL_URL)")
    version: str | None
    rig: str | None
    state: str = Field(
        description="its harvest state while online; offline: no heartbeat for "
        f"{OFFLINE_AFTER_S:.0f} s or stopped; unknown: rows but never a heartbeat"
    )
    online: bool
    this: bool = Field(description="the cell that answers")
    last_seen: dt.datetime | None = Field(description="its last heartbeat, UTC")
    picked_today: int = Field(description="attempts picked since 00:00 UTC")
    failed_today: int = Field(description="attempts that ended without the fruit in the bin")
    success_rate: float | None = Field(description="picked / (picked + failed) today, 0-1")
    median_cycle_s: float | None = Field(description="median attempt duration today, s")
    last_attempt_at: dt.datetime | None
    last_outcome: str | None
    mqtt: MqttStatusOut | None = Field(
        None, description="its live status on the farm's broker (none: no MQTT, or not heard)"
    )


class FarmCells(BaseModel):
    count: int
    day_start: dt.datetime = Field(description="the start of 'today', UTC")
    cells: list[CellOut]


@router.get("/cells", name="cells", response_model=FarmCells)
def cells(runtime: RuntimeDep) -> FarmCells:
    """Every cell in the shared store, by id."""
    now = dt.datetime.now(dt.UTC)
    day_start = now.replace(hour=0, minute=0, second=0, microsecond=0)
    live = runtime.mqtt.farm if runtime.mqtt is not None else None
    out = [
        CellOut(
            **vars(c),
            this=c.cell == runtime.store.cell,
            mqtt=vars(status) if live is not None and (status := live.get(c.cell)) else None,
        )
        for c in farm_cells(runtime.store, day_start=day_start, now=now)
    ]
    return FarmCells(count=len(out), day_start=day_start, cells=out)
