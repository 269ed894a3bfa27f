"""The FastAPI app: :func:`create_app` builds it from settings; its lifespan starts the
:class:`~app.service.runtime.Runtime` (rig, cell, loops, store) and stops it on exit."""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import SQLAlchemyError
from starlette.concurrency import run_in_threadpool

from app import __version__
from app.service.api import PREFIX, api_router, metrics
from app.service.api.errors import invalid_request, store_unavailable
from app.service.api.localise_fast import FastLocalise
from app.service.api.localise_worker import LocaliseWorker
from app.service.api.protect import install as install_protection
from app.service.priority import raise_this_thread
from app.service.runtime import Runtime
from app.service.settings import Settings

log = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parents[2] / "static"

PLACEHOLDER = f"""<!doctype html><meta charset="utf-8"><title>pickpoint</title>
<h1>pickpoint</h1><p>The operator dashboard is not built yet. Meanwhile:
<a href="{PREFIX}/docs">API</a> · <a href="{PREFIX}/state">state</a> ·
<a href="{PREFIX}/fruits">fruits</a></p>
<img src="{PREFIX}/cameras/fixed/stream.mjpg?annotated=true" width="640">
<img src="{PREFIX}/cameras/eih/stream.mjpg?annotated=true" width="640">"""


def operation_id(route: APIRoute) -> str:
    """``<router>_<name>``: the router's tag (one per router, its resource) and the route's
    name, e.g. ``cameras_frame``, ``jobs_create``; a generated client names its functions
    after these. A route without a tag (only ones outside the spec) keeps its name."""
    return f"{route.tags[0]}_{route.name}" if route.tags else route.name


def create_app(settings: Settings | None = None, runtime: Runtime | None = None) -> FastAPI:
    """The service. ``runtime`` defaults to one built from ``settings`` (default: from the
    environment); the app's lifespan starts and stops it."""
    if settings is None:
        settings = runtime.settings if runtime is not None else Settings()
    settings.check_exposure()
    runtime = runtime or Runtime(settings)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.stop_priority:
            raise_this_thread(what="the event loop")  # /stop is answered here
        await run_in_threadpool(runtime.start)  # starting a rig takes ~20 s
        base = f"http://{settings.host}:{settings.port}"
        log.info(
            "pickpoint %s: dashboard at %s/ , API at %s%s/docs", __version__, base, base, PREFIX
        )
        try:
            yield
        finally:
            await run_in_threadpool(app.state.localise.close)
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
        generate_unique_id_function=operation_id,
    )
    app.state.runtime = runtime
    app.state.localise = LocaliseWorker(runtime.methods)  # POST /localise's work
    app.add_middleware(FastLocalise, settings=settings)  # innermost: small bodies, no router
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST"],
            allow_headers=["Authorization", "Content-Type"],
        )
    install_protection(app, settings)  # Host, Origin, body size: before anything reads
    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(SQLAlchemyError, store_unavailable)
    app.include_router(api_router)
    app.include_router(metrics.router)  # GET /metrics, where Prometheus looks by default
    if (STATIC / "index.html").is_file():
        app.mount("/", StaticFiles(directory=STATIC, html=True), name="dashboard")
    else:

        @app.get("/", include_in_schema=False)
        def placeholder() -> HTMLResponse:
            return HTMLResponse(PLACEHOLDER)

    return app
