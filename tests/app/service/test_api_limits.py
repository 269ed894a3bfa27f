"""The request body limit: 413 with the limit named, before the body is read (Content-Length)
or as soon as a streamed body passes it (chunked); ``/stop`` answers meanwhile."""

from __future__ import annotations

import json
import socket
import threading
import time

import httpx2 as httpx
import numpy as np
import pytest

from app.service.api.limits import DEFAULT_MAX_BODY_BYTES
from app.service.api.schemas import MAX_OBSERVATIONS
from app.service.main import create_app
from tests.fixtures.service import live_server, make_settings, offline_client, random_observation

LIMIT = 4096


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with offline_client(tmp_path_factory.mktemp("limits"), max_body_bytes=LIMIT) as c:
        yield c


def body_of(n: int, seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    observations = []
    for _ in range(n):
        o = random_observation(rng)
        observations.append(
            {
                k: getattr(o, k).tolist()
                for k in ("c_fix", "c_eih", "T_base_fix", "T_base_eih", "ray_fix", "ray_eih")
            }
            | {"radius": float(o.radius)}
        )
    return json.dumps({"method": "analytical_ray", "observations": observations}).encode()


def test_a_body_over_the_limit_by_content_length_is_a_413_naming_it(client):
    r = client.post(
        "/api/v1/localise", content=b" " * (LIMIT + 1), headers={"Content-Type": "application/json"}
    )
    assert r.status_code == 413
    assert str(LIMIT) in r.json()["detail"] and "PICKPOINT_MAX_BODY_BYTES" in r.json()["detail"]
    assert client.post("/api/v1/stop").status_code == 503  # still answering (no cell)


def test_a_streamed_body_over_the_limit_is_a_413(client):
    def chunks():
        for _ in range(10):
            yield b" " * 1000

    r = client.post(
        "/api/v1/localise", content=chunks(), headers={"Content-Type": "application/json"}
    )
    assert r.status_code == 413 and str(LIMIT) in r.json()["detail"]
    assert client.post("/api/v1/stop").status_code == 503


def test_a_body_under_the_limit_is_served(client):
    body = body_of(2)
    assert len(body) < LIMIT
    r = client.post("/api/v1/localise", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 200 and len(r.json()["results"]) == 2


def test_the_default_limit_fits_the_largest_batch_without_clouds(tmp_path):
    body = body_of(MAX_OBSERVATIONS, seed=1)
    assert len(body) < DEFAULT_MAX_BODY_BYTES
    with offline_client(tmp_path) as c:
        assert c.app.state.runtime.settings.max_body_bytes == DEFAULT_MAX_BODY_BYTES
        r = c.post("/api/v1/localise", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 200 and len(r.json()["results"]) == MAX_OBSERVATIONS
        assert all("g" in e for e in r.json()["results"])


def _raw(port: int, head: str) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.sendall(head.encode())
    return s


def _status(s: socket.socket) -> int:
    data = b""
    while b"\r\n" not in data:
        data += s.recv(4096)
    return int(data.split(b" ")[1])


def test_a_live_server_refuses_without_reading_and_stop_answers_during_an_upload(tmp_path):
    app = create_app(make_settings(tmp_path, max_body_bytes=LIMIT))
    with live_server(app) as url:
        port = int(url.rsplit(":", 1)[1])
        head = "POST /api/v1/localise HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        head += "Content-Type: application/json\r\n"
        # 31 MB announced, none sent: the answer comes at once
        s = _raw(port, head + "Content-Length: 31000000\r\n\r\n")
        assert _status(s) == 413
        s.close()
        # a chunked upload that trickles in: /stop answers while it is open
        s = _raw(port, head + "Transfer-Encoding: chunked\r\n\r\n")
        s.sendall(b"400\r\n" + b" " * 0x400 + b"\r\n")
        t0 = time.perf_counter()
        assert httpx.post(url + "/api/v1/stop", timeout=10).status_code == 503
        assert time.perf_counter() - t0 < 2.0
        stop = threading.Event()

        def trickle():
            try:
                while not stop.is_set():
                    s.sendall(b"400\r\n" + b" " * 0x400 + b"\r\n")
                    time.sleep(0.01)
            except OSError:
                pass  # the server closed it after its 413

        sender = threading.Thread(target=trickle, daemon=True)
        sender.start()
        try:
            assert _status(s) == 413
        finally:
            stop.set()
            sender.join(5)
            s.close()
        assert httpx.post(url + "/api/v1/stop", timeout=10).status_code == 503


def test_the_start_is_frozen_out_of_the_collector(tmp_path):
    import gc

    gc.unfreeze()
    assert gc.get_freeze_count() == 0
    with offline_client(tmp_path) as c:
        # everything the start made, the app included, is never walked by a collection again
        assert gc.get_freeze_count() > 10_000
        assert c.get("/api/v1/health").status_code == 200
