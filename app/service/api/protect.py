"""The service's protective middleware, installed in one call from
:func:`app.service.main.create_app`.

Outermost first: :class:`FreezeHeapAfterStartup`, :class:`~app.service.api.guard.CrossSiteGuard`
(foreign Host 400, foreign Origin on a state change or WebSocket 403), then
:class:`~app.service.api.limits.BodyLimit` (413 over ``PICKPOINT_MAX_BODY_BYTES``), then whatever
the app has (CORS) and the routes.
"""

from __future__ import annotations

import gc
import logging
import time

from fastapi import FastAPI
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.service.api.guard import CrossSiteGuard
from app.service.api.limits import BodyLimit
from app.service.settings import Settings

log = logging.getLogger(__name__)


class FreezeHeapAfterStartup:
    """Once the app has started, collect and then freeze (:func:`gc.freeze`) what the start
    made: the modules, the cell, the models, some 200 000 objects that live as long as the
    process. A full collection walks every tracked object with the GIL held; on the 2-core VM
    it took 125 ms for the service without a cell, and it came, triggered by the allocations
    of a ``/localise`` batch in any thread, as a pause of the event loop that ``POST /stop``
    waited behind. Frozen, they are never walked again, and a full collection sees only
    what the service made since (0.0 ms right after)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "lifespan":
            await self.app(scope, receive, send)
            return

        async def frozen_send(message: Message) -> None:
            if message["type"] == "lifespan.startup.complete":
                t0 = time.perf_counter()
                gc.collect()
                gc.freeze()
                log.info(
                    "froze %d objects of the start out of the collector (%.0f ms)",
                    gc.get_freeze_count(),
                    (time.perf_counter() - t0) * 1e3,
                )
            await send(message)

        await self.app(scope, receive, frozen_send)


def install(app: FastAPI, settings: Settings) -> None:
    # add_middleware puts each new one outside the ones before it
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_middleware(CrossSiteGuard, settings=settings)
    app.add_middleware(FreezeHeapAfterStartup)
