"""Errors every router may meet, answered alike: a database that refuses (locked, disk full,
server gone) is a 503 that says so, never a 500; a body that does not validate is a 422 whose
echo of the request is small and valid JSON."""

from __future__ import annotations

import itertools
import json
import logging
import math
from typing import Any

from fastapi import Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.service.store.writes import first_line

log = logging.getLogger(__name__)


async def store_unavailable(request: Request, exc: Exception) -> JSONResponse:
    first = first_line(exc)
    log.error("%s %s: the store failed: %s", request.method, request.url.path, first)
    return JSONResponse(status_code=503, content={"detail": f"the store is unavailable: {first}"})


# What a 422 echoes back of the request: each string in ``input`` and ``loc``, and an input as
# JSON, at most this many characters; inputs this many levels deep; at most this many errors;
# messages (ours, but some quote the input) at most MAX_MESSAGE_CHARS. A huge bad body (a
# 20 000-point cloud of strings) must not come back, multiplied, in the reply, nor a deeply
# nested one exhaust the encoder's recursion.
MAX_ECHO_CHARS = 200
MAX_ECHO_DEPTH = 8
MAX_ERRORS = 50
MAX_MESSAGE_CHARS = 1000


async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
    """FastAPI's 422, except that what it echoes of the request stays valid JSON and small: a
    NaN sent in (Python's JSON parser accepts it) is echoed as the string "nan", a lone UTF-16
    surrogate (``"\\ud800"``, which no UTF-8 reply can carry) as its escape, an ``input``
    longer than :data:`MAX_ECHO_CHARS` of JSON as the start of that JSON followed by "…", and
    past :data:`MAX_ERRORS` errors one more saying how many were left out."""
    errors = exc.errors()
    detail = []
    for err in errors[:MAX_ERRORS]:
        err = dict(err)
        echoed = {"loc": json_safe(err.pop("loc", []))}
        if "input" in err:
            echo = json_safe(err.pop("input"), depth=MAX_ECHO_DEPTH)  # a string: cut already
            if isinstance(echo, dict | list):
                text = json.dumps(echo, ensure_ascii=False, default=str)
                if len(text) > MAX_ECHO_CHARS:
                    echo = text[:MAX_ECHO_CHARS] + "…"
            echoed["input"] = echo
        rest = json_safe(jsonable_encoder(err), max_chars=MAX_MESSAGE_CHARS)
        detail.append({"type": rest.pop("type", "invalid"), **echoed, **rest})
    if len(errors) > MAX_ERRORS:
        more = f"{len(errors) - MAX_ERRORS} more errors not shown"
        detail.append({"type": "too_many_errors", "loc": [], "msg": more})
    return JSONResponse(status_code=422, content={"detail": detail})


def json_safe(v: Any, depth: int = MAX_ECHO_DEPTH, max_chars: int = MAX_ECHO_CHARS) -> Any:
    """``v`` (JSON types) as a reply can carry it: non-finite floats as strings, strings
    encodable as UTF-8 (a lone surrogate becomes its ``\\udXXX`` escape) and at most
    ``max_chars`` long (then cut, ending in "…"), keys alike; what lies more than ``depth``
    levels down is "…". Of a list or object only the first ``max_chars`` items are kept: as
    JSON, more would be longer than an echo keeps anyway."""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, bytes | bytearray):  # a body FastAPI did not parse (not JSON)
        v = bytes(v[: max_chars * 4]).decode("utf-8", "backslashreplace")
    if isinstance(v, str):
        v = v.encode("utf-8", "backslashreplace").decode("utf-8")
        return v if len(v) <= max_chars else v[:max_chars] + "…"
    if isinstance(v, dict | list | tuple) and depth <= 0:
        return "…"
    if isinstance(v, dict):
        items = itertools.islice(v.items(), max_chars)
        return {json_safe(k, 0, max_chars): json_safe(x, depth - 1, max_chars) for k, x in items}
    if isinstance(v, list | tuple):
        return [json_safe(x, depth - 1, max_chars) for x in v[:max_chars]]
    return v
