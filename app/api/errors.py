"""Errors every router may meet, answered alike: a database that refuses (locked, disk full,
server gone) is a 503 that says so, never a 500."""

from __future__ import annotations

import logging

from fastapi import Request
from fastapi.responses import JSONResponse

from ..store.writes import first_line

log = logging.getLogger(__name__)


async def store_unavailable(request: Request, exc: Exception) -> JSONResponse:
    first = first_line(exc)
    log.error("%s %s: the store failed: %s", request.method, request.url.path, first)
    return JSONResponse(status_code=503, content={"detail": f"the store is unavailable: {first}"})
