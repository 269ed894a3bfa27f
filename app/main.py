"""The FastAPI app: :func:`create_app` builds it from settings; its lifespan starts the
:class:`~app.runtime.Runtime` (rig, cell, loops, store) and stops it on exit."""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import math
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import SQLAlchemyError
from starlette.concurrency import run_in_threadpool

from . import __version__
from .api import PREFIX, api_router
from .api.errors import store_unavailable
from .api.protect import install as install_protection
from .runtime import Runtime
from .settings import Settings

log = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parents[1] / "static"

PLACEHOLDER = f"""<!doctype html><meta charset="utf-8"><title>pickpoint</title>
<h1>pickpoint</h1><p>The operator dashboard is not built yet. Meanwhile:
<a href="{PREFIX}/docs">API</a> · <a href="{PREFIX}/state">state</a> ·
<a href="{PREFIX}/fruits">fruits</a></p>
<img src="{PREFIX}/cameras/fixed/stream.mjpg?annotated=true" width="640">
<img src="{PREFIX}/cameras/eih/stream.mjpg?annotated=true" width="640">"""


def create_app(settings: Settings | None = None, runtime: Runtime | None = None) -> FastAPI:
    """The service. ``runtime`` defaults to one built from ``settings`` (default: from the
    environment); the app's lifespan starts and stops it."""
    if settings is None:
        settings = runtime.settings if runtime is not None else Settings()
    settings.check_exposure()
    runtime = runtime or Runtime(settings)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        await run_in_threadpool(runtime.start)  # starting a rig takes ~20 s
        base = f"http://{settings.host}:{settings.port}"
        log.info(
            "pickpoint %s: dashboard at %s/ , API at %s%s/docs", __version__, base, base, PREFIX
        )
        try:
            yield
        finally:
            await run_in_threadpool(runtime.stop)

    app = FastAPI(
        title="pickpoint",
        version=__version__,
        description="Picking-point localisation and harvesting on a Franka FR3 cell. "
        "Units: metres, radians, seconds; transforms are 4×4 in the robot base frame.",
        lifespan=lifespan,
        openapi_url=f"{PREFIX}/openapi.json",
        docs_url=f"{PREFIX}/docs",
        redoc_url=None,
    )
    app.state.runtime = runtime
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST"],
            allow_headers=["Authorization", "Content-Type"],
        )
    install_protection(app, settings)  # Host, Origin, body size: before anything reads
    app.add_exception_handler(RequestValidationError, _invalid_request)
    app.add_exception_handler(SQLAlchemyError, store_unavailable)
    app.include_router(api_router)
    if (STATIC / "index.html").is_file():
        app.mount("/", StaticFiles(directory=STATIC, html=True), name="dashboard")
    else:

        @app.get("/", include_in_schema=False)
        def placeholder() -> HTMLResponse:
            return HTMLResponse(PLACEHOLDER)

    return app


# What a 422 echoes back of the request: each string in ``input`` and ``loc``, and an input as
# JSON, at most this many characters; inputs this many levels deep; at most this many errors;
# messages (ours, but some quote the input) at most MAX_MESSAGE_CHARS. A huge bad body (a
# 20 000-point cloud of strings) must not come back, multiplied, in the reply, nor a deeply
# nested one exhaust the encoder's recursion.
MAX_ECHO_CHARS = 200
MAX_ECHO_DEPTH = 8
MAX_ERRORS = 50
MAX_MESSAGE_CHARS = 1000


async def _invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
    """FastAPI's 422, except that what it echoes of the request stays valid JSON and small: a
    NaN sent in (Python's JSON parser accepts it) is echoed as the string "nan", a lone UTF-16
    surrogate (``"\\ud800"``, which no UTF-8 reply can carry) as its escape, an ``input``
    longer than :data:`MAX_ECHO_CHARS` of JSON as the start of that JSON followed by "…", and
    past :data:`MAX_ERRORS` errors one more saying how many were left out."""
    errors = exc.errors()
    detail = []
    for err in errors[:MAX_ERRORS]:
        err = dict(err)
        echoed = {"loc": _json_safe(err.pop("loc", []))}
        if "input" in err:
            echo = _json_safe(err.pop("input"), depth=MAX_ECHO_DEPTH)  # a string: cut already
            if isinstance(echo, dict | list):
                text = json.dumps(echo, ensure_ascii=False, default=str)
                if len(text) > MAX_ECHO_CHARS:
                    echo = text[:MAX_ECHO_CHARS] + "…"
            echoed["input"] = echo
        rest = _json_safe(jsonable_encoder(err), max_chars=MAX_MESSAGE_CHARS)
        detail.append({"type": rest.pop("type", "invalid"), **echoed, **rest})
    if len(errors) > MAX_ERRORS:
        more = f"{len(errors) - MAX_ERRORS} more errors not shown"
        detail.append({"type": "too_many_errors", "loc": [], "msg": more})
    return JSONResponse(status_code=422, content={"detail": detail})


def _json_safe(v, depth: int = MAX_ECHO_DEPTH, max_chars: int = MAX_ECHO_CHARS):
    """``v`` (JSON types) as a reply can carry it: non-finite floats as strings, strings
    encodable as UTF-8 (a lone surrogate becomes its ``\\udXXX`` escape) and at most
    ``max_chars`` long (then cut, ending in "…"), keys alike; what lies more than ``depth``
    levels down is "…". Of a list or object only the first ``max_chars`` items are kept: as
    JSON, more would be longer than an echo keeps anyway."""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, str):
        v = v.encode("utf-8", "backslashreplace").decode("utf-8")
        return v if len(v) <= max_chars else v[:max_chars] + "…"
    if isinstance(v, dict | list | tuple) and depth <= 0:
        return "…"
    if isinstance(v, dict):
        items = itertools.islice(v.items(), max_chars)
        return {_json_safe(k, 0, max_chars): _json_safe(x, depth - 1, max_chars) for k, x in items}
    if isinstance(v, list | tuple):
        return [_json_safe(x, depth - 1, max_chars) for x in v[:max_chars]]
    return v
