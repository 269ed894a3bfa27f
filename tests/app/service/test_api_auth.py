"""Access control: open on loopback without tokens, roles with tokens, refusals at start."""

from __future__ import annotations

import pytest
from pydantic import ValidationError
from starlette.websockets import WebSocketDisconnect

from app.service.main import create_app
from app.service.settings import SettingsError
from tests.fixtures.service import OPERATOR, VIEWER, WS, bearer, make_settings, offline_client


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("auth")
    with offline_client(tmp, viewer_tokens=[VIEWER], operator_tokens=[OPERATOR]) as c:
        yield c


def test_without_tokens_on_loopback_everything_is_open(tmp_path):
    with offline_client(tmp_path) as c:
        assert c.get("/api/v1/health").status_code == 200
        # /stop is allowed (then 503: there is no cell to stop)
        assert c.post("/api/v1/stop").status_code == 503


@pytest.mark.parametrize("path", ["/api/v1/health", "/api/v1/models", "/api/v1/harvests"])
def test_reading_needs_a_token(client, path):
    r = client.get(path)
    assert r.status_code == 401
    assert r.headers["www-authenticate"] == "Bearer"
    assert "token" in r.json()["detail"]
    assert client.get(path, headers=bearer("wrong-token-0123456789")).status_code == 401
    assert client.get(path, headers=bearer(VIEWER)).status_code == 200
    assert client.get(path, headers=bearer(OPERATOR)).status_code == 200


def test_no_route_takes_the_token_from_the_url(client):
    assert client.get("/api/v1/health", params={"token": VIEWER}).status_code == 401


@pytest.mark.parametrize("path", ["/api/v1/stop", "/api/v1/home"])
def test_control_needs_an_operator_token_in_the_header(client, path):
    assert client.post(path).status_code == 401
    r = client.post(path, headers=bearer(VIEWER))
    assert r.status_code == 403 and "operator" in r.json()["detail"]
    assert client.post(path, params={"token": OPERATOR}).status_code == 401
    assert client.post(path, headers=bearer(OPERATOR)).status_code == 503  # allowed; no cell


def test_training_is_for_operators(client):
    body = {"method": "lr", "dataset": "none-such"}
    assert client.post("/api/v1/models/train", json=body, headers=bearer(VIEWER)).status_code == 403
    r = client.post("/api/v1/models/train", json=body, headers=bearer(OPERATOR))
    assert r.status_code == 404 and "none-such" in r.json()["detail"]


def test_websocket_needs_a_token(client):
    with pytest.raises(WebSocketDisconnect) as e, client.websocket_connect(WS):
        pass
    assert e.value.code == 1008
    with pytest.raises(WebSocketDisconnect), client.websocket_connect(f"{WS}?token={VIEWER}"):
        pass
    with client.websocket_connect(WS, headers=bearer(OPERATOR)) as ws:
        hello = ws.receive_json()
    assert hello["type"] == "hello" and hello["data"]["role"] == "operator"


def test_a_non_loopback_host_without_an_operator_token_is_refused(tmp_path):
    settings = make_settings(tmp_path, host="0.0.0.0")
    with pytest.raises(SettingsError, match="PICKPOINT_OPERATOR_TOKENS"):
        create_app(settings)
    create_app(make_settings(tmp_path, host="0.0.0.0", operator_tokens=[OPERATOR]))


def test_short_tokens_are_refused(tmp_path):
    with pytest.raises(ValidationError, match="too short"):
        make_settings(tmp_path, operator_tokens=["secret"])


def test_tokens_come_comma_separated_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("PICKPOINT_VIEWER_TOKENS", f"{VIEWER}, {VIEWER}x")
    assert make_settings(tmp_path).viewer_tokens == [VIEWER, VIEWER + "x"]
    assert VIEWER not in repr(make_settings(tmp_path))


def test_cors_is_closed_by_default_and_opens_to_the_configured_origins(tmp_path):
    origin = {"Origin": "http://dashboard.example", "Access-Control-Request-Method": "GET"}
    with offline_client(tmp_path) as c:
        r = c.options("/api/v1/health", headers=origin)
        assert "access-control-allow-origin" not in r.headers
    with offline_client(tmp_path, cors_origins="http://dashboard.example") as c:
        r = c.options("/api/v1/health", headers=origin)
        assert r.headers["access-control-allow-origin"] == "http://dashboard.example"


def test_impossible_settings_are_refused_naming_the_field(tmp_path):
    with pytest.raises(ValidationError, match="home_q: joint 4"):
        make_settings(tmp_path, home_q=[0.0] * 7)
    with pytest.raises(ValidationError, match="unknown method"):
        make_settings(tmp_path, methods="analytical,best")
    with pytest.raises(ValidationError, match="PICKPOINT_ROBOT_IP"):
        make_settings(tmp_path, rig="real")
