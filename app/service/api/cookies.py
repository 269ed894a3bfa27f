"""The viewer cookie's value: ``<expiry>.<HMAC-SHA256 of it>`` under a secret made when the
process starts (a restart ends every session). See :mod:`app.service.api.session`."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time

from starlette.requests import HTTPConnection

COOKIE = "pickpoint_session"
TTL_S = 12 * 3600
_SECRET = secrets.token_bytes(32)  # per process, never written anywhere


def _mac(expiry: str) -> str:
    return hmac.new(_SECRET, expiry.encode(), hashlib.sha256).hexdigest()


def issue(now: float | None = None, ttl_s: float = TTL_S) -> str:
    expiry = str(int((time.time() if now is None else now) + ttl_s))
    return f"{expiry}.{_mac(expiry)}"


def valid(value: str | None, now: float | None = None) -> bool:
    """A value this process issued, not expired."""
    if not value or value.count(".") != 1:
        return False
    expiry, mac = value.split(".")
    if not expiry.isascii() or not expiry.isdigit():
        return False
    if not hmac.compare_digest(mac.encode(), _mac(expiry).encode()):
        return False
    return int(expiry) > (time.time() if now is None else now)


def cookie_viewer(conn: HTTPConnection) -> bool:
    """The connection carries a valid viewer cookie."""
    return valid(conn.cookies.get(COOKIE))
