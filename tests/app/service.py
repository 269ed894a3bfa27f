"""Helpers for the service tests: settings in a temporary folder, and an app without a cell."""

from __future__ import annotations

import contextlib
import socket
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from app.service.main import create_app
from app.service.settings import Settings
from localisation import geometry as g
from localisation.observation import Observation

OPERATOR = "operator-token-0123456789"
VIEWER = "viewer-token-0123456789"
BASE = "http://127.0.0.1"  # the TestClient's origin: the service's own
WS = "ws://127.0.0.1/api/v1/ws"  # websocket_connect does not use the base URL


def free_port() -> int:
    """A TCP port free on loopback now (for a live server in a test)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_settings(tmp: Path, **overrides) -> Settings:
    """Settings whose every file lives under ``tmp`` (``.env`` ignored)."""
    values = {
        "rig": "none",
        "database_url": f"sqlite:///{tmp}/pickpoint.db",
        "recordings_dir": tmp / "recordings",
        "calibration_dir": tmp / "calibration",
        "datasets_dir": tmp / "data",
        "models_dir": tmp / "models",
        "log_dir": tmp / "logs",
        "scene": False,  # tests that want the 3D scene or a recording turn them on
        "record": False,
        "allowed_hosts": ["testserver"],  # a plain TestClient's Host (offline_client asks BASE)
        **overrides,
    }
    return Settings(_env_file=None, **values)


@contextlib.contextmanager
def offline_client(tmp: Path, **overrides):
    """A TestClient on a service without a cell (rig ``none``), lifespan running; it asks for
    ``http://127.0.0.1`` (a Host the service answers, as a browser on loopback would)."""
    with TestClient(create_app(make_settings(tmp, **overrides)), base_url=BASE) as client:
        yield client


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def random_observation(rng: np.random.Generator, *, clouds: bool = False) -> Observation:
    """A fruit in the cell's reach seen by two cameras, with noise on the surface points."""
    G = rng.uniform([0.4, -0.2, 0.35], [0.65, 0.2, 0.65])
    r = rng.uniform(0.03, 0.045)
    T_fix = g.look_at(np.array([-0.15, 0.0, 1.15]) + rng.normal(0, 0.02, 3), G)
    T_eih = g.look_at(G + rng.uniform([-0.3, -0.1, 0.15], [-0.15, 0.1, 0.3]), G)
    ray_fix = T_fix[:3, 2] + rng.normal(0, 0.02, 3)
    ray_eih = T_eih[:3, 2] + rng.normal(0, 0.02, 3)
    extra = {}
    if clouds:
        for cam, T in (("fix", T_fix), ("eih", T_eih)):
            d = rng.normal(size=(600, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            d = d[d @ T[:3, 2] < -0.3][:150]  # the side facing the camera
            extra[f"cloud_{cam}"] = G + r * d + rng.normal(0, 0.001, d.shape)
    return Observation(
        c_fix=G - r * T_fix[:3, 2] + rng.normal(0, 0.003, 3),
        c_eih=G - r * T_eih[:3, 2] + rng.normal(0, 0.002, 3),
        T_base_fix=T_fix,
        T_base_eih=T_eih,
        ray_fix=ray_fix / np.linalg.norm(ray_fix),
        ray_eih=ray_eih / np.linalg.norm(ray_eih),
        radius=r,
        **extra,
    )


@contextlib.contextmanager
def live_server(app, port: int | None = None, **config):
    """``app`` served by uvicorn on a free loopback port in a thread; yields its base URL once
    it answers. ``log_config=None`` as ``pickpoint serve`` runs it (records reach the root
    logger, and pytest's caplog)."""
    import threading
    import time

    import httpx2 as httpx
    import uvicorn

    port = port or free_port()
    start_timeout = config.pop("start_timeout", 30.0)  # a service on a rig opens its cell first
    config = {"log_config": None, "log_level": "info", "timeout_graceful_shutdown": 2, **config}
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, **config))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + start_timeout
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the test server did not start")
        time.sleep(0.05)
    try:
        with contextlib.suppress(httpx.TransportError):
            httpx.get(url + "/api/v1/health", timeout=5)
        yield url
    finally:
        server.should_exit = True
        thread.join(30)


class FakeFrames:
    """Stands in for a runtime's perception loop: a new snapshot of two random colour images
    every ``period_s`` (``seq`` counting up), for the camera routes without a rig."""

    def __init__(self, period_s: float = 0.03, shape=(120, 160, 3)):
        import threading
        from types import SimpleNamespace

        self._ns, self.period_s = SimpleNamespace, period_s
        rng = np.random.default_rng(0)
        self.images = [rng.integers(0, 255, shape, dtype=np.uint8) for _ in range(4)]
        self.seq = 0
        self.latest = self._snapshot()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _snapshot(self):
        image = self.images[self.seq % len(self.images)]
        frame = self._ns(color=image)
        return self._ns(
            seq=self.seq,
            frames={"fix": frame, "eih": frame},
            perception=self._ns(detections={}),
        )

    def _run(self):
        while not self._stop.wait(self.period_s):
            self.seq += 1
            self.latest = self._snapshot()

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)
