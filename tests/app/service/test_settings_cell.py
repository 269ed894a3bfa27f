"""The cell identity: ``cell_id`` (env ``PICKPOINT_CELL_ID`` or ``CELL_ID``) and ``cell_url``,
and where it is carried besides the store: every event's envelope (the WebSocket's messages) and
the session recording's file name."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.service.settings import CELL_ID_PATTERN, Settings, default_cell_id
from app.views.rerun_log import session_file
from tests.fixtures.service import WS, offline_client


def test_default_is_a_slug_of_the_host_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("socket.gethostname", lambda: "orchard cell.7.example.org")
    assert default_cell_id() == "orchard-cell-7-example-org"
    monkeypatch.setattr("socket.gethostname", lambda: "x" * 100)
    assert default_cell_id() == "x" * 64
    monkeypatch.setattr("socket.gethostname", lambda: "")
    assert default_cell_id() == "cell"
    monkeypatch.delenv("CELL_ID", raising=False)
    monkeypatch.delenv("PICKPOINT_CELL_ID", raising=False)
    assert CELL_ID_PATTERN.fullmatch(Settings(_env_file=None).cell_id)


def test_both_env_names(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CELL_ID", "row-3_a")
    assert Settings(_env_file=None).cell_id == "row-3_a"
    monkeypatch.setenv("PICKPOINT_CELL_ID", "row-4")
    assert Settings(_env_file=None).cell_id == "row-4"  # the prefixed name wins
    monkeypatch.setenv("CELL_URL", "http://10.0.0.5:8000/")
    assert Settings(_env_file=None).cell_url == "http://10.0.0.5:8000"


@pytest.mark.parametrize("bad", ["", "a/b", "a b", "pickpoint/#", "+", "é", "x" * 65])
def test_a_bad_cell_id_names_the_field(bad: str) -> None:
    with pytest.raises(ValidationError, match="cell_id"):
        Settings(_env_file=None, cell_id=bad)


@pytest.mark.parametrize("bad", ["ftp://x", "x:8000", "http://"])
def test_a_bad_cell_url_names_the_field(bad: str) -> None:
    with pytest.raises(ValidationError, match="cell_url"):
        Settings(_env_file=None, cell_url=bad)


def test_every_event_carries_the_cell_in_its_envelope(tmp_path):
    with offline_client(tmp_path, cell_id="row-9") as c, c.websocket_connect(WS) as ws:
        ws.receive_json()  # the hello
        c.app.state.runtime.events.publish("harvest.attempt", {"outcome": "picked"})
        msg = ws.receive_json()
    assert msg["type"] == "harvest.attempt" and msg["cell"] == "row-9"
    assert msg["data"] == {"outcome": "picked"}


def test_the_recording_file_names_the_cell(tmp_path):
    p = session_file(tmp_path, 7, cell="row-9")
    assert p.parent == tmp_path and p.name.endswith("-row-9-session7.rrd")
