"""``GET /metrics`` scraped and read back with prometheus-client's own parser: the attempt
counter moves when an attempt is stored (this cell's only), job states, WebSocket clients,
recorder bytes, perception rates and stage timings from a real perception loop (stand-in
cameras, the colour detector), and the viewer token when tokens are set."""

from __future__ import annotations

import dataclasses
import time

from prometheus_client.parser import text_string_to_metric_families

from app import __version__
from app.service.perception import PerceptionLoop
from app.service.store import Store
from localisation.detection.colour import ColourDetector
from tests.fixtures.frames import frame
from tests.fixtures.service import VIEWER, WS, bearer, offline_client


def scrape(client, **kw) -> dict[tuple[str, tuple], float]:
    """``{(sample name, sorted labels): value}`` as the parser reads the page."""
    r = client.get("/metrics", **kw)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/plain")
    out = {}
    for family in text_string_to_metric_families(r.text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def test_attempts_jobs_ws_and_recordings_are_counted(tmp_path, db_url):
    rec = tmp_path / "recordings"
    rec.mkdir()
    (rec / "old.rrd").write_bytes(b"x" * 1234)
    with offline_client(tmp_path, database_url=db_url, cell_id="m1", recordings_dir=rec) as c:
        store: Store = c.app.state.runtime.store
        key = (("cell", "m1"), ("method", "analytical"), ("outcome", "picked"))
        before = scrape(c)
        info = (("cell", "m1"), ("rig", "none"), ("version", __version__))
        assert before[("pickpoint_cell_info", info)] == 1
        assert ("pickpoint_harvest_attempts_total", key) not in before
        assert before[("pickpoint_store_up", (("cell", "m1"),))] == 1
        assert before[("pickpoint_recordings_bytes", (("cell", "m1"),))] == 1234
        store.record_attempt(method="analytical", outcome="picked")  # what a harvest stores
        store.record_attempt(method="analytical", outcome="picked")
        Store(store.engine, cell="other").record_attempt(method="analytical", outcome="picked")
        job = store.create_job(method="analytical")
        store.update_job(job.id, status="running")
        after = scrape(c)
        assert after[("pickpoint_harvest_attempts_total", key)] == 2  # not the other cell's
        assert after[("pickpoint_harvest_jobs", (("cell", "m1"), ("status", "running")))] == 1
        assert after[("pickpoint_websocket_clients", (("cell", "m1"),))] == 0
        with c.websocket_connect(WS) as ws:
            ws.receive_json()  # the hello: the subscription is open
            assert scrape(c)[("pickpoint_websocket_clients", (("cell", "m1"),))] == 1


def test_viewer_token_when_tokens_are_set(tmp_path):
    operator = "operator-token-0123456789"
    with offline_client(tmp_path, viewer_tokens=[VIEWER], operator_tokens=[operator]) as c:
        assert c.get("/metrics").status_code == 401
        assert c.get("/metrics", headers=bearer("not-a-token-0123456789")).status_code == 401
        assert scrape(c, headers=bearer(VIEWER))


class _Camera:
    """A stand-in camera: the synthetic frame of tests/fixtures/frames.py, stamped now."""

    def __init__(self, key: str):
        self.key = key

    def read(self, timeout: float = 1.0):
        time.sleep(0.01)
        return dataclasses.replace(frame(self.key), stamp=time.time())


def test_perception_rates_and_stage_timings(tmp_path):
    cameras = {"fix": _Camera("fix"), "eih": _Camera("eih")}
    loop = PerceptionLoop(cameras, ColourDetector(), lambda: [], max_hz=20.0)
    with offline_client(tmp_path, cell_id="p1") as c:
        assert ("pickpoint_perception_cycle_hz", (("cell", "p1"),)) not in scrape(c)
        c.app.state.runtime.perception = loop
        loop.start()
        try:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                m = scrape(c)
                if m.get(("pickpoint_perception_cycle_hz", (("cell", "p1"),)), 0) > 0:
                    break
                time.sleep(0.2)
        finally:
            loop.stop()
    assert m[("pickpoint_perception_cycle_hz", (("cell", "p1"),))] > 0
    for cam in cameras:
        assert m[("pickpoint_camera_frame_hz", (("camera", cam), ("cell", "p1")))] > 0
    stages = {dict(k[1])["stage"]: v for k, v in m.items()
              if k[0] == "pickpoint_perception_stage_seconds"}  # fmt: skip
    assert {"capture", "cycle"} <= set(stages)
    assert 0.01 <= stages["capture"] <= stages["cycle"] < 5.0  # seconds: the 10 ms reads
    assert m[("pickpoint_perception_errors_total", (("cell", "p1"),))] == 0
