"""``POST /localise`` with a small body, answered before the router.

One observation per request is the common call, and its work is a tenth of a millisecond;
FastAPI's way to it (matching the path against every route, solving the viewer dependency and
the body's stand-in model, building the request and the response) cost about as much again
(profiled with ``RIG=none``: 0.25–0.5 ms of the app's 0.5–0.7 ms). :class:`FastLocalise` is a
plain ASGI middleware, installed inside the protective ones (Host and Origin checks, the body
limit: :mod:`app.service.api.protect`) and CORS, that takes such a request itself only when
every step would have ended in a 200: the viewer role the route's dependency would grant
(:func:`app.service.api.auth.connection_role`, the same function), a JSON body of at most
:data:`~app.service.api.localise_worker.LOOP_MAX_BYTES` that the fast reader takes as it is,
and a method that is ready (:meth:`LocaliseWorker.quick`). Its reply is the route's, byte for
byte. Any other request (no token, a body pydantic must judge, an untrained learner, a large
batch) goes on to the route with its body replayed, so every refusal stays the route's 4xx
with its message.
"""

from __future__ import annotations

from starlette.requests import HTTPConnection
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.service.api import PREFIX
from app.service.api.auth import connection_role
from app.service.api.localise_worker import LOOP_MAX_BYTES, LocaliseWorker
from app.service.settings import Settings

PATH = f"{PREFIX}/localise"
_JSON = b"application/json"


class FastLocalise:
    """Answers small ``POST /localise`` bodies that would get a 200 (see the module)."""

    def __init__(self, app: ASGIApp, *, settings: Settings, path: str = PATH) -> None:
        self.app, self.settings, self.path = app, settings, path

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] != self.path or scope["method"] != "POST":
            await self.app(scope, receive, send)
            return
        conn = HTTPConnection(scope)
        if not _json(scope) or connection_role(conn, self.settings, cookie=True) is None:
            await self.app(scope, receive, send)
            return
        messages, raw = await _read_small(receive)
        reply = None
        if raw is not None:
            worker: LocaliseWorker = scope["app"].state.localise
            reply = worker.quick(raw)
        if reply is None:
            await self.app(scope, _replay(messages, receive), send)
            return
        headers = [(b"content-length", str(len(reply)).encode()), (b"content-type", _JSON)]
        await send({"type": "http.response.start", "status": 200, "headers": headers})
        await send({"type": "http.response.body", "body": reply})


def _json(scope: Scope) -> bool:
    """The content type is ``application/json`` (any other goes the route's way)."""
    for name, value in scope["headers"]:
        if name == b"content-type":
            return value.split(b";", 1)[0].strip().lower() == _JSON
    return False


async def _read_small(receive: Receive) -> tuple[list[Message], bytes | None]:
    """The messages received and the whole body, or None for the body when it is larger
    than :data:`LOOP_MAX_BYTES` (reading stops there) or the client went away."""
    messages: list[Message] = []
    size = 0
    while True:
        message = await receive()
        messages.append(message)
        if message["type"] != "http.request":
            return messages, None
        size += len(message.get("body", b""))
        if size > LOOP_MAX_BYTES:
            return messages, None
        if not message.get("more_body", False):
            return messages, b"".join(m.get("body", b"") for m in messages)


def _replay(messages: list[Message], receive: Receive) -> Receive:
    """``receive`` that gives ``messages`` again first, then the rest of the request."""
    pending = list(messages)

    async def replayed() -> Message:
        return pending.pop(0) if pending else await receive()

    return replayed
