"""Access control: bearer tokens from the settings, two roles.

- ``viewer`` (``PICKPOINT_VIEWER_TOKENS``): every GET and the WebSocket.
- ``operator`` (``PICKPOINT_OPERATOR_TOKENS``): everything a viewer may, and what changes the
  cell: jobs, stop, home, training, calibration.

With no token configured at all, every request is allowed; the settings refuse that on a
non-loopback host (:meth:`app.settings.Settings.check_exposure`). Otherwise a request without a
known token gets 401, a viewer on an operator route 403. Browsers cannot set headers on an
``<img>`` or a WebSocket, so viewer routes also take the token as ``?token=``; operator routes
take it only from the ``Authorization: Bearer`` header.
"""

from __future__ import annotations

import secrets
from typing import Annotated, Literal

from fastapi import Depends, HTTPException
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.requests import HTTPConnection

from .deps import SettingsDep
from .schemas import problem

Role = Literal["viewer", "operator"]

_bearer = HTTPBearer(auto_error=False, description="a viewer or operator token")


def role_of(token: str | None, settings) -> Role | None:
    """The role a token grants (None: none)."""
    if settings.open_access:
        return "operator"
    if not token:
        return None
    # compare against every token, so timing says nothing about which one matched
    operator = any([secrets.compare_digest(token, t) for t in settings.operator_tokens])
    viewer = any([secrets.compare_digest(token, t) for t in settings.viewer_tokens])
    return "operator" if operator else "viewer" if viewer else None


def connection_role(conn: HTTPConnection, settings, *, allow_query: bool) -> Role | None:
    """The role of an HTTP request or WebSocket from its header (or ``?token=``)."""
    scheme, _, token = conn.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not token:
        token = conn.query_params.get("token") if allow_query else None
    return role_of(token.strip() if token else None, settings)


def _unauthorised(detail: str) -> HTTPException:
    return HTTPException(401, detail, headers={"WWW-Authenticate": "Bearer"})


def require_viewer(
    conn: HTTPConnection,
    settings: SettingsDep,
    _creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Role:
    role = connection_role(conn, settings, allow_query=True)
    if role is None:
        raise _unauthorised("a viewer or operator token is needed (Authorization: Bearer TOKEN)")
    return role


def require_operator(
    conn: HTTPConnection,
    settings: SettingsDep,
    _creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Role:
    role = connection_role(conn, settings, allow_query=False)
    if role is None:
        raise _unauthorised("an operator token is needed (Authorization: Bearer TOKEN)")
    if role != "operator":
        raise HTTPException(403, "this needs an operator token; a viewer token only reads")
    return role


Viewer = Depends(require_viewer)
Operator = Depends(require_operator)
VIEWER_ERRORS = {401: problem("no token, or an unknown one")}
OPERATOR_ERRORS = {**VIEWER_ERRORS, 403: problem("a viewer token on an operator route")}
