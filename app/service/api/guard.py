"""Cross-site and DNS-rebinding protection, as a pure ASGI middleware in front of the app.

1. **Host.** A request whose ``Host`` is not one of this service's names answers 400. The
   names are the loopback ones (``localhost``, ``127.0.0.1``, ``::1``), ``PICKPOINT_HOST`` and
   ``PICKPOINT_ALLOWED_HOSTS`` (``*``: any). A page on ``evil.example`` whose name an attacker
   re-points at 127.0.0.1 (DNS rebinding) is same-origin with itself, not with us: its
   requests carry ``Host: evil.example`` and are refused here.
2. **Origin.** A state-changing request (any method but GET, HEAD, OPTIONS) that carries an
   ``Origin`` other than the service's own (the scheme-less ``host:port`` the browser sent in
   ``Host``) or one in ``PICKPOINT_CORS_ORIGINS`` answers 403, and so does one without an
   Origin whose ``Sec-Fetch-Site`` says it came from another site. Browsers send ``Origin``
   on every cross-origin POST, with or without a preflight; curl and scripts send none and
   pass as before.
3. **WebSocket.** A handshake whose ``Origin`` is foreign (by the same rule) is refused
   before it is accepted: browsers let any page open a WebSocket anywhere, and only the
   Origin says whose page it is.

:func:`from_own_page` is the rule :mod:`app.service.api.auth` uses to grant the open-access
operator.
"""

from __future__ import annotations

import logging
from urllib.parse import urlsplit

from starlette.datastructures import Headers
from starlette.requests import HTTPConnection
from starlette.types import ASGIApp, Receive, Scope, Send

from app.service.api.limits import send_problem
from app.service.settings import Settings

log = logging.getLogger(__name__)

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
DEFAULT_PORTS = {"http": 80, "ws": 80, "https": 443, "wss": 443}
POLICY_VIOLATION = 1008


def _split_host(host: str, scheme: str) -> tuple[str, int | None]:
    """``(name, port)`` of a ``Host`` value (``[::1]:8000`` → ``("::1", 8000)``)."""
    parts = urlsplit(f"//{host}")
    try:
        port = parts.port
    except ValueError:
        port = -1  # not a port: matches nothing
    return (parts.hostname or "").lower(), port or DEFAULT_PORTS.get(scheme)


def _origin_key(origin: str) -> tuple[str, int | None] | None:
    parts = urlsplit(origin.strip())
    if parts.scheme not in ("http", "https") or not parts.hostname:
        return None  # "null" (a sandboxed frame, a file), or not an origin at all
    return _split_host(parts.netloc, parts.scheme)


def _own(headers: Headers, scheme: str) -> tuple[str, int | None] | None:
    host = headers.get("host")
    return _split_host(host, scheme) if host else None


def _from_own_page(headers: Headers, scheme: str, also: frozenset[str] = frozenset()) -> bool:
    origin = headers.get("origin")
    if origin is None:
        return headers.get("sec-fetch-site", "").lower() not in ("cross-site", "same-site")
    key = _origin_key(origin)
    return (key is not None and key == _own(headers, scheme)) or origin.rstrip("/") in also


def origin_allowed(headers: Headers, scheme: str, settings: Settings) -> bool:
    """The request came from no page (no Origin, not cross-site), this service's own page,
    or a configured CORS origin."""
    return _from_own_page(headers, scheme, frozenset(o.rstrip("/") for o in settings.cors_origins))


def from_own_page(conn: HTTPConnection) -> bool:
    """No page sent this (no Origin, not cross-site), or the service's own page did: the
    requests the open-access operator role is granted to (a configured CORS origin is not)."""
    if conn.headers.get("origin") is None:
        return _from_own_page(conn.headers, "http")  # no Origin: the scheme plays no part
    return _from_own_page(conn.headers, conn.url.scheme)


class CrossSiteGuard:
    """Host check on every request; Origin check on state-changing ones and WebSockets."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app, self.settings = app, settings
        names = {
            *LOOPBACK_NAMES,
            settings.host.lower(),
            *(h.lower() for h in settings.allowed_hosts),
        }
        self.any_host = "*" in names
        self.hosts = frozenset(n.strip("[]") for n in names)

    def host_allowed(self, headers: Headers, scheme: str) -> bool:
        if self.any_host:
            return True
        own = _own(headers, scheme)
        return own is not None and own[0] in self.hosts

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers, scheme = Headers(scope=scope), scope.get("scheme", "http")
        if not self.host_allowed(headers, scheme):
            host = headers.get("host", "")
            log.warning(
                "refused a request for Host %r (not one of this service's names)", host[:80]
            )
            await self._refuse(
                kind,
                receive,
                send,
                400,
                f"Host {host[:80]!r} is not one of this service's names: use "
                "http://127.0.0.1:PORT, or add the name to PICKPOINT_ALLOWED_HOSTS",
            )
            return
        unsafe = kind == "websocket" or scope["method"] not in SAFE_METHODS
        if unsafe and not origin_allowed(headers, scheme, self.settings):
            origin = headers.get("origin") or headers.get("sec-fetch-site", "")
            log.warning(
                "refused a cross-site %s from %r", scope.get("method", "WebSocket"), origin[:80]
            )
            await self._refuse(
                kind,
                receive,
                send,
                403,
                f"cross-site request refused: origin {origin[:80]!r} is not this service's "
                "own (the dashboard) nor one of PICKPOINT_CORS_ORIGINS",
            )
            return
        await self.app(scope, receive, send)

    @staticmethod
    async def _refuse(kind: str, receive: Receive, send: Send, status: int, detail: str) -> None:
        if kind == "http":
            await send_problem(send, status, detail)
        else:  # closing before accepting: the server answers the handshake with 403
            await receive()  # websocket.connect
            await send(
                {
                    "type": "websocket.close",
                    "code": POLICY_VIOLATION,
                    "reason": detail.encode("ascii", "replace").decode()[:120],
                }
            )
