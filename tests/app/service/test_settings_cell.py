"""The cell identity: ``cell_id`` (env ``PICKPOINT_CELL_ID`` or ``CELL_ID``) and ``cell_url``."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.service.settings import CELL_ID_PATTERN, Settings, default_cell_id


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
