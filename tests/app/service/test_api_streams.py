"""MJPEG streams: each frame encoded once for all the clients of one camera and quality, and a
limit on how many streams are open (503 with a message past it)."""

from __future__ import annotations

import threading
import time

import httpx2 as httpx
import pytest

from app.service.api import cameras
from app.service.main import create_app
from tests.fixtures.service import FakeFrames, live_server, make_settings

BOUNDARY = b"--" + cameras.BOUNDARY.encode()


def read_parts(url: str, n: int, out: list, errors: list) -> None:
    """The JPEGs of ``n`` parts of an MJPEG stream, appended to ``out``."""
    try:
        with httpx.stream("GET", url, timeout=20) as r:
            assert r.status_code == 200, r.status_code
            data = b""
            for chunk in r.iter_bytes():
                data += chunk
            for part in data.split(BOUNDARY)[1:]:
                out.append(part.split(b"\r\n\r\n", 1)[1].rstrip(b"\r\n"))
    except Exception as e:  # reported by the test, not lost in the thread
        errors.append(e)


@pytest.fixture
def served(tmp_path, request):
    app = create_app(make_settings(tmp_path, **getattr(request, "param", {})))
    with live_server(app, log_level="warning") as url, FakeFrames() as frames:
        app.state.runtime.perception = frames
        try:
            yield url, app
        finally:
            app.state.runtime.perception = None


def test_several_clients_share_one_encode_per_frame(served, monkeypatch):
    url, app = served
    calls = []
    real = cameras.encode

    def counted(*args):
        calls.append(args[0].seq)
        return real(*args)

    monkeypatch.setattr(cameras, "encode", counted)
    clients, n = 6, 8
    got: list[list[bytes]] = [[] for _ in range(clients)]
    errors: list = []
    stream = f"{url}/api/v1/cameras/fixed/stream.mjpg?frames={n}&quality=60"
    threads = [
        threading.Thread(target=read_parts, args=(stream, n, got[k], errors))
        for k in range(clients)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert not errors, errors
    assert [len(g) for g in got] == [n] * clients
    assert all(g[0][:2] == b"\xff\xd8" for g in got)  # JPEG
    encoder = app.state.mjpeg.encoders[("fix", False, 60)]
    assert encoder.encodes == len(calls)
    assert len(set(calls)) == len(calls), "a frame was encoded twice"
    # every JPEG any client got came from one of those encodes: far fewer than one per client
    assert len({jpeg for g in got for jpeg in g}) <= len(calls) < clients * n / 2, len(calls)


def test_a_single_frame_reuses_the_streams_encode(served, monkeypatch):
    url, app = served
    calls = []
    real = cameras.encode
    monkeypatch.setattr(cameras, "encode", lambda *a: calls.append(1) or real(*a))
    app.state.runtime.perception._stop.set()  # the frame stays the same from here on
    time.sleep(0.1)
    for _ in range(3):
        r = httpx.get(f"{url}/api/v1/cameras/fixed/frame.jpg?quality=50", timeout=10)
        assert r.status_code == 200 and r.content[:2] == b"\xff\xd8"
    assert len(calls) == 1


@pytest.mark.parametrize("served", [{"mjpeg_clients": 2}], indirect=True)
def test_past_the_client_limit_a_stream_is_a_503_with_a_message(served):
    url, _ = served
    stream = f"{url}/api/v1/cameras/eih/stream.mjpg"
    with (
        httpx.Client(timeout=10) as a,
        httpx.Client(timeout=10) as b,
        a.stream("GET", stream) as r1,
        b.stream("GET", stream) as r2,
    ):
        assert r1.status_code == r2.status_code == 200
        # both streaming (an abandoned iterator would close its response: keep them)
        parts = r1.iter_bytes(), r2.iter_bytes()
        assert all(b"image/jpeg" in next(p) for p in parts)
        r3 = httpx.get(stream, timeout=10)
        assert r3.status_code == 503
        assert "PICKPOINT_MJPEG_CLIENTS=2" in r3.json()["detail"]
    # the streams closed: a new one is served again once the server has seen them go
    deadline = time.monotonic() + 10
    while True:
        with httpx.stream("GET", stream + "?frames=1", timeout=10) as r:
            if r.status_code == 200:
                assert b"image/jpeg" in r.read()
                break
        assert time.monotonic() < deadline, "the closed streams still count"
        time.sleep(0.2)
