"""The service's protective middleware, installed in one call from :func:`app.main.create_app`.

Outermost first: :class:`~app.api.guard.CrossSiteGuard` (foreign Host 400, foreign Origin on a
state change or WebSocket 403), then :class:`~app.api.limits.BodyLimit` (413 over
``PICKPOINT_MAX_BODY_BYTES``), then whatever the app has (CORS) and the routes.
"""

from __future__ import annotations

from fastapi import FastAPI

from ..settings import Settings
from .guard import CrossSiteGuard
from .limits import BodyLimit


def install(app: FastAPI, settings: Settings) -> None:
    # add_middleware puts each new one outside the ones before it
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_middleware(CrossSiteGuard, settings=settings)
