"""``pickpoint bench service``: the service's figures, its API side by side with an older
revision's.

1. One perception cycle with the frames in hand (:mod:`.perception`: captured once from the
   rig, replayed with the rig stopped): median ms and each stage's share, the default methods,
   at home and at the observation poses.
2. The API of this code and of ``--baseline REV`` (default :data:`BASELINE_REV`, the service
   before its fast ``/localise``; ``none``: this code alone), each a ``pickpoint serve`` in a
   child process (the old one from a ``git worktree`` of REV, run by this interpreter), one
   keep-alive connection each: ``GET /health`` (median ms), ``POST /localise`` one observation
   per request (median ms) and batches of 1000 (observations/s), for ``analytical_ray`` and
   ``adaboost``. Two phases:

   - ``none``: ``RIG=none``, both services up at once, the measurements in rounds, each round
     taking them in turn and alternating which service goes first;
   - ``sim``: the simulated rig, the service's perception loop running (and its scene and
     recording). The arm takes one client, so one service at a time joins the one rig, in
     blocks old, new, new, old.

3. WebSocket telemetry with 5 clients (this code, on the rig): messages per second per client
   and latency (publish time stamped in the message → receipt; same machine clock).

The figures as JSON, and with ``--plot OUT.png`` both phases old against new beside the targets
(≤ 1 ms a request, ≥ 10 000 observations/s). The rig runs on ``--host``/``--port`` (default
127.0.0.88:1388, apart from other rigs). ``--no-rig`` measures the ``none`` phase alone (1 and
3 are left out), without starting a rig.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import statistics
import sys
import threading
import time

import numpy as np

from app.commands.bench.machine import machine
from app.commands.bench.perception import BASELINE_REV as PERCEPTION_BASELINE
from app.commands.bench.perception import capture_frames, perception_cycle
from app.commands.bench.served import Client, serve_child, worktree

log = logging.getLogger(__name__)

__all__ = ["bench_service", "sample_observations", "serve_child"]  # serve_child: bench stop's

BASELINE_REV = "36f213f"  # the service before /localise computed whole batches
TARGET_MS = 1.0  # one observation per request, median
TARGET_OBS_PER_S = 10_000.0  # batches of 1000
BATCH = 1000
METHODS = ("analytical_ray", "adaboost")
MEASURES = ("GET /health", *(f"{m} ×{n}" for n in (1, BATCH) for m in METHODS))
ROUNDS = 5  # of the none phase
SIM_BLOCKS = ("old", "new", "new", "old")


def bench_service(args: argparse.Namespace) -> dict:
    from robot.sim.process import sim_rig

    host, port = args.host or "127.0.0.88", args.port or 1388
    measure_s = max(args.seconds / 4, 2.0)  # per measure, service and phase
    rig = not args.no_rig
    perception = telemetry = sim = None
    if rig:
        _progress(f"perception: capturing frames from the rig on {host}:{port}")
        with sim_rig(args.scenario, host=host, port=port) as running:
            frames = capture_frames(running)
        perception = perception_cycle(frames, min(args.n, 200))
    bodies = _bodies(args.seed)
    baseline = args.baseline or BASELINE_REV
    baseline = baseline if baseline.lower() != "none" else None
    commit = None
    with contextlib.ExitStack() as stack:
        sources = {"new": None}
        if baseline is not None:
            tree, commit = stack.enter_context(worktree(baseline))
            sources["old"] = tree
            _progress(f"baseline {baseline} ({commit[:12]}) checked out in {tree}")
        none = _phase_none(sources, bodies, measure_s)
        if rig:
            with sim_rig(args.scenario, host=host, port=port):
                sim, telemetry = _phase_sim(sources, bodies, measure_s, host, port)
    result = {
        "benchmark": "service",
        "machine": machine(),
        "perception_cycle": perception,
        "api": {
            "baseline": {"rev": baseline, "commit": commit},
            "connection": "one keep-alive HTTP/1.1 connection per service (http.client)",
            "targets": {
                "one_per_request_median_ms": TARGET_MS,
                "batch_obs_per_s": TARGET_OBS_PER_S,
            },
            "none": none,
            **({"sim": sim} if sim is not None else {}),
        },
        "websocket_telemetry": telemetry,
    }
    _table(result)
    if args.plot:
        plot(result, args.plot)
        _progress(f"plot in {args.plot}")
    return result


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options only this benchmark reads (``pickpoint bench`` registers them)."""
    p.add_argument(
        "--baseline",
        metavar="REV",
        help="service, perception: the revision measured beside this code (none: this code "
        f"alone; default: service {BASELINE_REV}, perception {PERCEPTION_BASELINE})",
    )
    p.add_argument(
        "--no-rig",
        action="store_true",
        help="service: the RIG=none phase only (no rig: no perception cycle, sim phase or "
        "telemetry)",
    )


# ---------------------------------------------------------------------------- phases


def _phase_none(sources: dict, bodies: dict, measure_s: float) -> dict:
    samples: dict = {name: {m: [] for m in MEASURES} for name in sources}
    with contextlib.ExitStack() as stack:
        bases = {}
        for name, source in sources.items():
            _progress(f"none: starting the {name} service (RIG=none)")
            bases[name] = stack.enter_context(serve_child(rig="none", source=source))
        clients = {name: stack.enter_context(Client(base)) for name, base in bases.items()}
        order = list(sources)
        for r in range(ROUNDS):
            for measure in MEASURES:
                for name in order:
                    samples[name][measure] += _run(
                        clients[name], measure, bodies, measure_s / ROUNDS
                    )
            order.reverse()
            _progress(f"none: round {r + 1}/{ROUNDS} done")
    return {name: _figures(s) for name, s in samples.items()}


def _phase_sim(sources: dict, bodies: dict, measure_s: float, host: str, port: int):
    samples: dict = {name: {m: [] for m in MEASURES} for name in sources}
    blocks = [b for b in SIM_BLOCKS if b in sources]
    telemetry = None
    for k, name in enumerate(blocks):
        _progress(f"sim: block {k + 1}/{len(blocks)}, the {name} service joins the rig")
        with serve_child(host, port, source=sources[name]) as base, Client(base) as client:
            time.sleep(2.0)  # its loops (perception, scene, recording) under way
            share = measure_s / blocks.count(name)
            for measure in MEASURES:
                samples[name][measure] += _run(client, measure, bodies, share)
            if name == "new" and telemetry is None:
                telemetry = _telemetry(base, 5, measure_s)
    return {name: _figures(s) for name, s in samples.items()}, telemetry


def _bodies(seed: int) -> dict:
    out = {}
    for n in (1, BATCH):
        observations = sample_observations(n, seed)
        for m in METHODS:
            out[f"{m} ×{n}"] = json.dumps({"method": m, "observations": observations}).encode()
    return out


def _run(client: Client, measure: str, bodies: dict, seconds: float) -> list[float]:
    """Requests of ``measure`` back to back for ``seconds`` (at least 3): each one's seconds.
    The first, untimed, opens the connection again if the server closed it meanwhile."""
    method, path, body = "GET", "/api/v1/health", None
    if measure != "GET /health":
        method, path, body = "POST", "/api/v1/localise", bodies[measure]
    client.request(method, path, body)
    times: list[float] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end or len(times) < 3:
        t0 = time.perf_counter()
        status, reply = client.request(method, path, body)
        times.append(time.perf_counter() - t0)
        if status != 200:
            raise RuntimeError(f"{measure}: HTTP {status}: {reply[:300]!r}")
    return times


def _figures(samples: dict[str, list[float]]) -> dict:
    out = {}
    for measure, times in samples.items():
        figures = {
            "requests": len(times),
            "median_ms": round(statistics.median(times) * 1e3, 3),
            "p90_ms": round(float(np.percentile(times, 90)) * 1e3, 3),
        }
        if measure.endswith(f"×{BATCH}"):
            figures["observations_per_s"] = round(BATCH * len(times) / sum(times), 1)
        out[measure] = figures
    return out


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


# ---------------------------------------------------------------------------- output


def _progress(text: str) -> None:
    print(f"bench service: {text}", file=sys.stderr, flush=True)


def _table(result: dict) -> None:
    api = result["api"]
    print(f"pickpoint's API on {result['machine']}, baseline {api['baseline']['rev']}")
    print(f"{'phase':<6}{'measure':<22}{'old median ms':>15}{'new median ms':>15}{'new obs/s':>11}")
    for phase in (p for p in ("none", "sim") if p in api):
        figures = api[phase]
        for measure in MEASURES:
            old = figures.get("old", {}).get(measure, {}).get("median_ms")
            new = figures["new"][measure]
            rate = new.get("observations_per_s")
            print(
                f"{phase:<6}{measure:<22}{old if old is not None else '-':>15}"
                f"{new['median_ms']:>15}{rate if rate is not None else '':>11}"
            )


def plot(result: dict, path: str) -> None:
    """Per phase: one observation per request and ``GET /health`` (median ms), and batches of
    1000 (observations/s), old beside new, the targets marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    api = result["api"]
    phases = [p for p in ("none", "sim") if p in api]
    fig, axes = plt.subplots(len(phases), 2, figsize=(9, 3 * len(phases)), squeeze=False)
    latency = [m for m in MEASURES if not m.endswith(f"×{BATCH}")]
    batches = [m for m in MEASURES if m.endswith(f"×{BATCH}")]
    for row, phase in enumerate(phases):
        figures = api[phase]
        names = [n for n in ("old", "new") if n in figures]
        for col, (measures, key, unit, fmt) in enumerate(
            (
                (latency, "median_ms", "median ms", "{:.2f}"),
                (batches, "observations_per_s", "observations/s", "{:,.0f}"),
            )
        ):
            ax = axes[row][col]
            x = np.arange(len(measures))
            for k, name in enumerate(names):
                values = [figures[name][m][key] for m in measures]
                bars = ax.bar(x + (k - (len(names) - 1) / 2) * 0.38, values, 0.38, label=name)
                ax.bar_label(bars, fmt=fmt, fontsize=7)
            target = TARGET_MS if col == 0 else TARGET_OBS_PER_S
            ax.axhline(target, color="k", ls="--", lw=0.8, label="target")
            ax.set_xticks(x, [m.replace(" ×", "\n×") for m in measures], fontsize=8)
            ax.set_ylabel(unit)
            ax.set_title(
                f"RIG={phase}" + (" + perception loop" if phase == "sim" else ""), fontsize=9
            )
            ax.legend(fontsize=7)
    rev = api["baseline"]["rev"] or "none"
    fig.suptitle(
        f"pickpoint bench service: old ({rev}) and new, on {result['machine']}", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
