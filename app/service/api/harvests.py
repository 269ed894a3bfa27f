"""``GET /harvests``: the attempt records in the store, filtered, as JSON or CSV, and
``GET /harvests/counts``: how many by cell, method and outcome. Both farm-wide unless
``?cell=``; an unknown query parameter is a 422 (see app/service/api/farm.py)."""

from __future__ import annotations

import csv
import datetime as dt
import io
from collections.abc import Iterable
from typing import Annotated, Literal

from fastapi import APIRouter, Query
from fastapi.responses import Response
from pydantic import BaseModel

from app.service.api.auth import VIEWER_ERRORS, Viewer
from app.service.api.deps import RuntimeDep
from app.service.api.farm import NO_CELL_FOUND, UNKNOWN, CellFilter, KnownQuery
from app.service.api.schemas import AttemptOut, Attempts
from app.service.store import AttemptFilter
from app.service.store.farm import counts
from app.service.store.models import Attempt
from app.service.store.repository import INT64_MAX

router = APIRouter(
    tags=["harvests"],
    dependencies=[Viewer, KnownQuery],
    responses={**VIEWER_ERRORS, **UNKNOWN, **NO_CELL_FOUND},
)

CSV_COLUMNS = [
    "id",
    "cell",
    "job_id",
    "session_id",
    "method",
    "outcome",
    "fruit_id",
    "g_x",
    "g_y",
    "g_z",
    "truth_x",
    "truth_y",
    "truth_z",
    "error_mm",
    "started_at",
    "finished_at",
    "duration_s",
]


UTC_MIN = dt.datetime.min.replace(tzinfo=dt.UTC)
UTC_MAX = dt.datetime.max.replace(tzinfo=dt.UTC)


def _utc(t: dt.datetime | None) -> dt.datetime | None:
    """A query time; one without a zone is taken as UTC. A time whose UTC instant lies beyond
    what a datetime holds (e.g. 9999-12-31T23:59-01:00) is taken as the nearest one it holds:
    as a bound it selects the same attempts."""
    if t is None:
        return None
    if t.tzinfo is None:
        return t.replace(tzinfo=dt.UTC)
    try:
        return t.astimezone(dt.UTC)
    except OverflowError:
        return UTC_MAX if t.year == dt.MAXYEAR else UTC_MIN


def attempt_out(a: Attempt) -> AttemptOut:
    def vec(prefix: str) -> list[float] | None:
        v = [getattr(a, f"{prefix}_{c}") for c in "xyz"]
        return None if v[0] is None else v

    return AttemptOut(
        id=a.id,
        cell=a.cell,
        job_id=a.job_id,
        session_id=a.session_id,
        method=a.method,
        outcome=a.outcome,
        fruit_id=a.fruit_id,
        g=vec("g"),
        truth=vec("truth"),
        error_mm=a.error_mm,
        started_at=a.started_at,
        finished_at=a.finished_at,
        duration_s=a.duration_s,
        detail=a.detail,
    )


def to_csv(rows: Iterable[Attempt]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for a in rows:
        values = [getattr(a, c) for c in CSV_COLUMNS]
        writer.writerow(
            ["" if v is None else v.isoformat() if hasattr(v, "isoformat") else v for v in values]
        )
    return out.getvalue()


@router.get(
    "/harvests",
    name="list",
    response_model=Attempts,
    responses={200: {"content": {"text/csv": {}}, "description": "JSON, or CSV with format=csv"}},
)
def harvests(
    runtime: RuntimeDep,
    cell: CellFilter,
    method: str | None = None,
    outcome: str | None = None,
    job_id: Annotated[int | None, Query(ge=1, le=INT64_MAX)] = None,
    since: Annotated[dt.datetime | None, Query(description="started at or after (UTC)")] = None,
    until: Annotated[dt.datetime | None, Query(description="started before (UTC)")] = None,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
    offset: Annotated[int, Query(ge=0, le=INT64_MAX)] = 0,
    format: Literal["json", "csv"] = "json",
) -> Attempts | Response:
    """Attempts in the order they started (metres, mm for ``error_mm``, seconds)."""
    rows = runtime.store.list_attempts(
        AttemptFilter(
            cell=cell,
            method=method,
            outcome=outcome,
            job_id=job_id,
            since=_utc(since),
            until=_utc(until),
            limit=limit,
            offset=offset,
        )
    )
    if format == "csv":
        headers = {"Content-Disposition": 'attachment; filename="harvests.csv"'}
        return Response(to_csv(rows), media_type="text/csv", headers=headers)
    return Attempts(count=len(rows), attempts=[attempt_out(a) for a in rows])


class Count(BaseModel):
    cell: str
    method: str
    outcome: str
    count: int


class Counts(BaseModel):
    total: int
    counts: list[Count]


@router.get("/harvests/counts", name="counts", response_model=Counts)
def harvest_counts(
    runtime: RuntimeDep,
    cell: CellFilter,
    since: Annotated[dt.datetime | None, Query(description="started at or after (UTC)")] = None,
    until: Annotated[dt.datetime | None, Query(description="started before (UTC)")] = None,
) -> Counts:
    """Attempts by cell, method and outcome (every cell's unless ``cell``)."""
    rows = counts(runtime.store, cell=cell, since=_utc(since), until=_utc(until))
    out = [Count(cell=c, method=m, outcome=o, count=n) for c, m, o, n in rows]
    return Counts(total=sum(c.count for c in out), counts=out)
