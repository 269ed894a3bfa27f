"""``/api/v1/ws``: telemetry (at the telemetry rate) and events, as JSON text messages
``{"type", "time", "data"}`` (see :mod:`app.service.events` for the types).

Each client has its own bounded queue on the event bus: a client that reads too slowly misses
messages (never delaying the loops or other clients), and one whose queue stays full for the
bus's ``slow_after_s`` is closed with code 1013. The first message is ``hello``. Clients may
send ``{"type": "ping"}`` and get ``pong``; anything else is ignored.

A client shows its role with the viewer cookie (``POST /api/v1/session``) or an
``Authorization: Bearer`` header; a handshake from a foreign ``Origin`` is refused before
this runs (:mod:`app.service.api.guard`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app import __version__
from app.service.api.auth import connection_role
from app.service.api.deps import RuntimeDep
from app.service.events import Subscription, event_json

log = logging.getLogger(__name__)

router = APIRouter(tags=["websocket"])

TRY_AGAIN_LATER = 1013
POLICY_VIOLATION = 1008


@router.websocket("/ws")
async def ws(websocket: WebSocket, runtime: RuntimeDep) -> None:
    # a foreign Origin never gets here (app.service.api.guard); the token comes as the viewer cookie
    # from POST /session, or in the Authorization header from a client that can send one
    role = connection_role(websocket, runtime.settings, cookie=True)
    if role is None:
        await websocket.close(
            POLICY_VIOLATION, "a token is needed: POST /api/v1/session first, or Authorization"
        )
        return
    await websocket.accept()
    sub = runtime.events.subscribe(runtime.settings.ws_queue)
    try:
        hello = {
            "version": __version__,
            "role": role,
            "telemetry_hz": runtime.settings.telemetry_hz,
        }
        await websocket.send_text(event_json("hello", hello))
        tasks = {
            asyncio.create_task(_send(websocket, sub)),
            asyncio.create_task(_receive(websocket, sub)),
        }
        overflow = asyncio.create_task(sub.overflowed.wait())
        done, pending = await asyncio.wait(tasks | {overflow}, return_when=asyncio.FIRST_COMPLETED)
        for t in pending:
            t.cancel()
        for t in pending:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect):
                await t
        # Every finished task's exception is retrieved (both may have ended at once), and the
        # first that is not the client leaving is raised.
        errors = [t.exception() for t in done - {overflow}]
        for error in errors:
            if error is not None and not isinstance(error, WebSocketDisconnect):
                raise error
        if overflow in done:
            log.warning("closing a WebSocket client that fell behind (%d dropped)", sub.dropped)
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await websocket.close(TRY_AGAIN_LATER, f"too slow: {sub.dropped} messages dropped")
    except WebSocketDisconnect:
        pass  # the client left; nothing to report
    finally:
        runtime.events.unsubscribe(sub)


async def _send(websocket: WebSocket, sub: Subscription) -> None:
    while True:
        await websocket.send_text(await sub.get())


async def _receive(websocket: WebSocket, sub: Subscription) -> None:
    while True:
        text = await websocket.receive_text()
        try:
            kind = json.loads(text).get("type")
        except (ValueError, AttributeError):
            continue
        if kind == "ping":  # answered through the queue: one sender per socket
            sub.offer(event_json("pong", {}))
