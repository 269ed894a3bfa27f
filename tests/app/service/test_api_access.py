"""Cross-site and rebinding protection, the viewer cookie, and tokens that never reach a log.

Without tokens (open access on loopback) the service's own page and scripts may operate, a
page from anywhere else may not; a foreign Host is refused; the cookie from POST /session
reads and streams but never moves the arm.
"""

from __future__ import annotations

import inspect
import logging

import httpx2 as httpx
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from websockets.sync.client import connect

from app.service import logredact
from app.service.api import auth, cookies, deps
from app.service.main import create_app
from tests.fixtures.service import (
    BASE,
    OPERATOR,
    VIEWER,
    WS,
    bearer,
    live_server,
    make_settings,
    offline_client,
)

OWN = {"Origin": BASE}
FOREIGN = {"Origin": "http://evil.example"}
BODYLESS = ["/api/v1/stop", "/api/v1/home", "/api/v1/harvest/resume"]


@pytest.fixture(scope="module")
def open_client(tmp_path_factory):
    with offline_client(tmp_path_factory.mktemp("open")) as c:
        yield c


@pytest.fixture(scope="module")
def token_client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tokens")
    with offline_client(tmp, viewer_tokens=[VIEWER], operator_tokens=[OPERATOR]) as c:
        yield c


def test_a_foreign_host_is_refused_with_a_message(tmp_path):
    app = create_app(make_settings(tmp_path, allowed_hosts=[]))
    with TestClient(app, base_url="http://evil.example") as c:
        r = c.get("/api/v1/health")
        assert r.status_code == 400
        assert "evil.example" in r.json()["detail"] and "ALLOWED_HOSTS" in r.json()["detail"]
        assert c.post("/api/v1/stop").status_code == 400
        for host in ("127.0.0.1:8000", "localhost", "[::1]:8000"):
            assert c.get("/api/v1/health", headers={"Host": host}).status_code == 200, host
    with TestClient(create_app(make_settings(tmp_path, allowed_hosts=["cell.lan"]))) as c:
        assert c.get("/api/v1/health", headers={"Host": "cell.lan:8000"}).status_code == 200
        assert c.get("/api/v1/health", headers={"Host": "evil.example"}).status_code == 400


@pytest.mark.parametrize("path", BODYLESS)
def test_a_cross_origin_bodyless_post_without_a_token_is_refused(open_client, path):
    r = open_client.post(path, headers=FOREIGN)
    assert r.status_code == 403
    assert "cross-site" in r.json()["detail"] and "evil.example" in r.json()["detail"]
    # a page's request without an Origin that the browser marks cross-site, and the null origin
    assert open_client.post(path, headers={"Sec-Fetch-Site": "cross-site"}).status_code == 403
    assert open_client.post(path, headers={"Origin": "null"}).status_code == 403


@pytest.mark.parametrize("path", BODYLESS)
def test_the_same_from_the_dashboards_own_origin_or_a_script_gets_through(open_client, path):
    for headers in (OWN, {"Sec-Fetch-Site": "same-origin", **OWN}, {}):
        r = open_client.post(path, headers=headers)
        # allowed: the route itself answers (no cell here, or no job), never 400/401/403
        assert r.status_code not in (400, 401, 403), (headers, r.status_code, r.text)
    assert open_client.post("/api/v1/stop", headers=OWN).status_code == 503  # no cell to stop


def test_a_configured_cors_origin_passes_the_guard_but_does_not_operate_openly(tmp_path):
    origin = "http://dashboard.example"
    with offline_client(tmp_path, cors_origins=origin) as c:
        r = c.post("/api/v1/stop", headers={"Origin": origin})
        assert r.status_code == 403 and "dashboard's own page" in r.json()["detail"]
        body = {"method": "analytical", "observations": [{"c_fix": [0.5, 0, 0.5]}]}
        assert c.post("/api/v1/localise", json=body, headers={"Origin": origin}).status_code == 200
    with offline_client(tmp_path, cors_origins=origin, operator_tokens=[OPERATOR]) as c:
        r = c.post("/api/v1/stop", headers={"Origin": origin, **bearer(OPERATOR)})
        assert r.status_code == 503  # allowed by its token; no cell


def test_reading_from_another_page_is_not_a_state_change(open_client):
    assert open_client.get("/api/v1/health", headers=FOREIGN).status_code == 200


def test_a_websocket_from_a_foreign_origin_is_refused(open_client):
    with (
        pytest.raises(WebSocketDisconnect) as e,
        open_client.websocket_connect(WS, headers=FOREIGN),
    ):
        pass
    assert e.value.code == 1008
    with open_client.websocket_connect(WS, headers=OWN) as ws:
        assert ws.receive_json()["data"]["role"] == "operator"
    with open_client.websocket_connect(WS) as ws:  # a script: no Origin
        assert ws.receive_json()["type"] == "hello"


def test_a_websocket_from_a_foreign_origin_is_refused_by_a_live_server(tmp_path):
    with live_server(create_app(make_settings(tmp_path))) as url:
        ws_url = url.replace("http", "ws", 1) + "/api/v1/ws"
        with pytest.raises(Exception, match="403"):
            connect(ws_url, origin="http://evil.example", open_timeout=10)
        with connect(ws_url, origin=url, open_timeout=10) as ws:
            assert '"hello"' in ws.recv(timeout=10)


def test_the_cookie_grants_viewer_but_never_operator(token_client):
    c = token_client
    assert c.post("/api/v1/session").status_code == 401
    c.cookies.clear()
    for token in (VIEWER, OPERATOR):  # an operator's cookie is a viewer's too
        r = c.post("/api/v1/session", headers=bearer(token))
        assert r.status_code == 200 and r.json()["role"] == "viewer"
        set_cookie = r.headers["set-cookie"].lower()
        assert "httponly" in set_cookie and "samesite=strict" in set_cookie
        assert "path=/api/v1" in set_cookie
        value = r.cookies[cookies.COOKIE]  # the client keeps it, as a browser would
        assert c.get("/api/v1/health").status_code == 200
        for path in BODYLESS:
            assert c.post(path).status_code == 401, path
        assert c.post("/api/v1/session").status_code == 401  # it cannot renew itself
        with c.websocket_connect(WS) as ws:
            assert ws.receive_json()["data"]["role"] == "viewer"
        c.cookies.clear()
    expiry, mac = value.split(".")
    c.cookies.set(cookies.COOKIE, f"{int(expiry) + 1}.{mac}")
    assert c.get("/api/v1/health").status_code == 401
    c.cookies.clear()
    assert not cookies.valid(cookies.issue(ttl_s=-1))
    assert not cookies.valid("1.2.3") and not cookies.valid("٣٣.x")


def test_a_non_ascii_bearer_token_is_a_401_not_a_500(token_client):
    for token in ("tökén-that-is-long-enough", "日本語のトークンです"):
        raw = f"Bearer {token}".encode()
        r = token_client.get("/api/v1/health", headers={"Authorization": raw})
        assert r.status_code == 401, (token, r.status_code)
        assert token_client.post("/api/v1/stop", headers={"Authorization": raw}).status_code == 401
    assert auth.role_of("ünïcödé-token-0123456789", make_settings_tokens()) is None


def make_settings_tokens():
    import types

    return types.SimpleNamespace(
        operator_tokens=[OPERATOR, "tōken-0123456789abc"], viewer_tokens=[]
    )


def test_a_non_ascii_configured_token_is_matched_as_utf8():
    settings = make_settings_tokens()
    assert auth.role_of("tōken-0123456789abc", settings) == "operator"
    assert auth.role_of(OPERATOR, settings) == "operator"
    assert auth.role_of(VIEWER, settings) is None


def test_the_access_dependencies_are_async_and_never_enter_the_thread_pool():
    for fn in (
        deps.get_runtime,
        deps.get_settings,
        deps.get_cell,
        deps.get_snapshot,
        auth.require_viewer,
        auth.require_viewer_header,
        auth.require_operator,
    ):
        assert inspect.iscoroutinefunction(fn), fn.__name__


def test_no_token_reaches_a_log_line_of_a_live_server(tmp_path, caplog):
    logredact.install()
    caplog.set_level(logging.DEBUG)
    app = create_app(make_settings(tmp_path, viewer_tokens=[VIEWER], operator_tokens=[OPERATOR]))
    with live_server(app) as url:
        with httpx.Client(base_url=url, timeout=10) as client:
            assert client.get(f"/api/v1/health?token={OPERATOR}").status_code == 401
            assert client.get("/api/v1/health", headers=bearer(VIEWER)).status_code == 200
            assert client.post("/api/v1/stop", headers=bearer(OPERATOR)).status_code == 503
            client.get(f"/api/v1/cameras/fixed/stream.mjpg?annotated=true&token={VIEWER}")
            client.get(f"/api/v1/nowhere?access_token={OPERATOR}&x=1")
        ws_url = url.replace("http", "ws", 1) + f"/api/v1/ws?token={VIEWER}"
        with connect(ws_url, additional_headers=bearer(OPERATOR), open_timeout=10) as ws:
            ws.recv(timeout=10)
    # the server's records (the clients here log their own requests, token and all)
    server = [r for r in caplog.records if r.name.startswith(("uvicorn", "app", "fastapi"))]
    lines = [caplog.handler.format(r) for r in server]
    access = [line for line in lines if "/api/v1/" in line]
    assert len(access) >= 5, lines  # the access log was captured: the check below means something
    assert any("token=[redacted]" in line for line in access), access
    for line in lines:
        assert OPERATOR not in line and VIEWER not in line, line


def test_the_redaction_catches_headers_and_query_strings():
    text = (
        "GET /x?a=1&token=abc123456789 Authorization: Bearer s3cr3t-0123 "
        "{'authorization': 'Bearer other-secret'} pickpoint_session=1.ff"
    )
    clean = logredact.redact(text)
    for secret in ("abc123456789", "s3cr3t-0123", "other-secret", "1.ff"):
        assert secret not in clean
    assert clean.count("[redacted]") == 4 and "GET /x?a=1&" in clean
