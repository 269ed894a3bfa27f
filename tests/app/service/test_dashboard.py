"""The dashboard's files and the endpoints it relies on, without a cell: served at /, every
API path app.js calls exists in the OpenAPI spec, /scene says what is on, /models carries the
paper's MED, and the 3D scene is refused off loopback."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pydantic import ValidationError

from tests.fixtures.service import make_settings, offline_client

STATIC = Path(__file__).resolve().parents[3] / "static"


def test_the_dashboard_is_served_at_the_root(tmp_path):
    with offline_client(tmp_path) as c:
        page = c.get("/")
        assert page.status_code == 200 and "EMERGENCY STOP" in page.text
        for asset in re.findall(r'(?:src|href)="([a-z]+\.(?:js|css))"', page.text):
            r = c.get("/" + asset)
            assert r.status_code == 200 and len(r.content) > 1000, asset


def _spec_patterns(spec: dict) -> list[re.Pattern]:
    out = []
    for path in spec["paths"]:
        rx = re.sub(r"\{[^}]+\}", "[^/]+", path.removeprefix("/api/v1"))
        out.append(re.compile(f"^{rx}$"))
    return out


def test_every_api_path_the_dashboard_calls_is_in_the_spec(tmp_path):
    js = (STATIC / "app.js").read_text()
    called = set(re.findall(r'(?:api|act)\((?:"[^"]*", )?[`"](/[^`"?]*)', js))
    called |= {m.replace("${name}", "fixed") for m in re.findall(r"\$\{API\}(/[^`?]*)", js)}
    called = {re.sub(r"\$\{[^}]+\}", "1", p.replace("${q}", "")) for p in called}
    assert {"/health", "/stop", "/home", "/harvest/jobs", "/models", "/scene"} <= called, called
    with offline_client(tmp_path) as c:
        spec = c.get("/api/v1/openapi.json").json()
    patterns = _spec_patterns(spec) + [re.compile("^/ws$")]
    unknown = [p for p in called if not any(rx.match(p) for rx in patterns)]
    assert not unknown, unknown


def test_scene_info_without_a_cell(tmp_path):
    with offline_client(tmp_path, scene=True, record=True) as c:
        body = c.get("/api/v1/scene").json()
    assert body["enabled"] is False and body["port"] is None and body["recording"] is None
    assert body["method_colours"]["sphere_fit"] == [0, 158, 115]


def test_models_show_the_papers_med_beside_each_learner(tmp_path):
    with offline_client(tmp_path) as c:
        learners = {m["method"]: m for m in c.get("/api/v1/models").json()["learners"]}
    assert learners["lr"]["paper_med_mm"] == 4.46 and learners["lr"]["med_mm"] is None


def test_the_3d_scene_stays_on_loopback(tmp_path):
    with pytest.raises(ValidationError, match="no access control"):
        make_settings(tmp_path, scene_host="0.0.0.0")
    assert make_settings(tmp_path, scene_host="127.0.0.2").scene_host == "127.0.0.2"


def test_replay_opens_the_file_in_this_environments_rerun_viewer(tmp_path, capsys):
    from app.cli import main
    from app.commands.replay import viewer_command

    cmd = viewer_command(tmp_path / "a.rrd", web=True, port=9999)
    assert Path(cmd[0]).name == "rerun" and cmd[-1].endswith("a.rrd") and "9999" in cmd
    assert main(["replay", str(tmp_path / "missing.rrd")]) == 2
    (tmp_path / "x.txt").write_text("no")
    assert main(["replay", str(tmp_path / "x.txt")]) == 2
    assert "not a rerun recording" in capsys.readouterr().out
