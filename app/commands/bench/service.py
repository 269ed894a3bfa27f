"""``pickpoint bench service``: the service's figures on the simulated rig.

1. One perception cycle with the frames in hand (:mod:`.bench_perception`: captured once from
   the rig, replayed with the rig stopped): median ms and each stage's share (detect, surface,
   associate, localise), the default methods, at home and at the observation poses.
2. ``POST /localise`` throughput on a running ``pickpoint serve`` (a child process joined to the
   same rig): one observation per request and batches of 100, one keep-alive connection.
3. WebSocket telemetry with 5 clients: messages per second per client and latency (publish time
   stamped in the message → receipt; same machine clock).

The rig runs on ``--host``/``--port`` (default 127.0.0.88:1388, apart from other rigs).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from app.commands.bench.machine import machine

log = logging.getLogger(__name__)


def bench_service(args: argparse.Namespace) -> dict:
    from app.commands.bench.perception import capture_frames, perception_cycle
    from robot.sim.process import sim_rig

    host, port = args.host or "127.0.0.88", args.port or 1388
    phase_s = max(args.seconds / 4, 2.0)
    with sim_rig(args.scenario, host=host, port=port) as rig:
        frames = capture_frames(rig)
    perception = perception_cycle(frames, min(args.n, 200))
    with sim_rig(args.scenario, host=host, port=port), serve_child(host, port) as base:
        localise = {
            "1_per_request": _localise(base, 1, phase_s, args.seed),
            "100_per_request": _localise(base, 100, phase_s, args.seed),
        }
        telemetry = _telemetry(base, 5, phase_s)
    return {
        "benchmark": "service",
        "machine": machine(),
        "perception_cycle": perception,
        "localise": localise,
        "websocket_telemetry": telemetry,
    }


@contextlib.contextmanager
def serve_child(rig_host: str, rig_port: int):
    """``pickpoint serve`` in a child process on a free port, joined to the running rig."""
    import httpx2 as httpx

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tmp = tempfile.mkdtemp(prefix="pickpoint-bench-")
    env = {
        **os.environ,
        "PICKPOINT_RIG_HOST": rig_host,
        "PICKPOINT_RIG_PORT": str(rig_port),
        "PICKPOINT_DATABASE_URL": f"sqlite:///{tmp}/bench.db",
        "PICKPOINT_LOG_DIR": tmp,
    }
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", str(port)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(base + "/api/v1/fruits").status_code == 200:
                    break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"pickpoint serve did not come up (exit {proc.poll()})")
            time.sleep(0.2)
        yield base
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            log.warning("pickpoint serve did not stop within 30 s; killing it")
            proc.kill()
            proc.wait()


def sample_observations(n: int, seed: int) -> list[dict]:
    """Fruit in the cell's reach seen from the two cameras' usual places (metres, base frame)."""
    from localisation import geometry as g

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        G = rng.uniform([0.4, -0.2, 0.35], [0.65, 0.2, 0.65])
        T_fix = g.look_at(np.array([-0.15, 0.0, 1.15]), G)
        T_eih = g.look_at(G + rng.uniform([-0.3, -0.1, 0.15], [-0.15, 0.1, 0.3]), G)
        out.append(
            {
                "c_fix": (G - 0.035 * T_fix[:3, 2] + rng.normal(0, 0.003, 3)).tolist(),
                "c_eih": (G - 0.035 * T_eih[:3, 2] + rng.normal(0, 0.002, 3)).tolist(),
                "T_base_fix": T_fix.tolist(),
                "T_base_eih": T_eih.tolist(),
            }
        )
    return out


def _localise(base: str, batch: int, seconds: float, seed: int) -> dict:
    import httpx2 as httpx

    body = {"method": "analytical_ray", "observations": sample_observations(batch, seed)}
    times = []
    with httpx.Client(base_url=base, timeout=30) as client:
        client.post("/api/v1/localise", json=body).raise_for_status()  # warm up
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t0 = time.perf_counter()
            r = client.post("/api/v1/localise", json=body)
            times.append(time.perf_counter() - t0)
            r.raise_for_status()
    total = sum(times)
    return {
        "method": "analytical_ray",
        "requests": len(times),
        "requests_per_s": round(len(times) / total, 1),
        "observations_per_s": round(len(times) * batch / total, 1),
        "median_ms": round(statistics.median(times) * 1e3, 2),
    }


def _telemetry(base: str, clients: int, seconds: float) -> dict:
    from websockets.sync.client import connect

    url = base.replace("http", "ws", 1) + "/api/v1/ws"
    counts = [0] * clients
    latency: list[list[float]] = [[] for _ in range(clients)]
    start = threading.Barrier(clients)

    def client(k: int) -> None:
        with connect(url, max_size=None) as ws:
            ws.recv()  # hello
            start.wait()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                m = json.loads(ws.recv(timeout=5))
                if m["type"] == "telemetry":
                    counts[k] += 1
                    latency[k].append(time.time() - m["time"])

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(seconds + 30)
    every = [x for v in latency for x in v]
    return {
        "clients": clients,
        "seconds": seconds,
        "messages_per_s": [round(c / seconds, 1) for c in counts],
        "latency_ms_median": round(statistics.median(every) * 1e3, 2),
        "latency_ms_p99": round(float(np.percentile(every, 99)) * 1e3, 2),
    }
