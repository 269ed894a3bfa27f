"""``pickpoint bench stop``: how long ``POST /api/v1/stop`` takes, alone and under load.

The stop is the one request that must never wait. The service runs as ``pickpoint serve`` in a
child process on the simulated rig (``--host``/``--port``, default 127.0.0.90:1390, apart
from other rigs), or is the one at ``--url`` (then ``--token`` is an operator token for it,
if it has tokens). Two phases, each ``-n`` stops (default 300) one every 20 ms on one
keep-alive connection:

1. alone;
2. while ``--localisers`` threads (default 3) post the largest ``/localise`` batch back to
   back (``MAX_OBSERVATIONS`` observations without clouds, every field given, 0.83 MB:
   the schema's largest batch without clouds, under the default body limit) and
   ``--mjpeg`` clients (default 50) read the cameras' annotated MJPEG streams, as
   dashboards do. The load runs in a process of its own, so that its clients do not share
   the interpreter lock with the stops being timed, and at a lower CPU priority
   (``--load-nice``, default 10): the clients it stands for are other machines (farm
   software, operators' browsers), and on the cell's own cores at the service's priority
   their side of the work (making 0.83 MB bodies, reading 50 streams) took CPU from the
   service that no remote client takes. Niced, the service answered more of the load
   (14–16 batches/s against 10–12, on the 2-core VM), since it got the CPU to do so.

Reported per phase: median, p99, max (ms) and n, against the target p99 ≤ 20 ms, and what
the load achieved (localise requests/s, MJPEG frames/s over all clients). A table on stdout,
the figures as JSON too (``--json OUT``), both phases' distributions as a plot (``--plot
OUT.png``). Beside each stop, ``OPTIONS /api/v1/stop`` (a 405 from the router, on the event
loop, no halt) shows how long a request waits before its route runs, apart from the halt.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import multiprocessing
import os
import queue
import statistics
import sys
import threading
import time
from multiprocessing.synchronize import Event as EventType

import numpy as np

from app.commands.bench.machine import machine

log = logging.getLogger(__name__)

TARGET_P99_MS = 20.0
PERIOD_S = 0.02


def bench_stop(args: argparse.Namespace) -> dict:
    n = min(args.n, 300) if args.n == 1000 else args.n  # the shared default is for sampling
    logging.getLogger("httpx2").setLevel(logging.WARNING)  # a line per request otherwise
    with _target(args) as (base, headers):
        _progress("the service is up; stops alone")
        alone, alone_ms = _stops(base, headers, n, "alone")
        with _load(base, headers, args.localisers, args.mjpeg, args.load_nice) as achieved:
            time.sleep(2.0)  # let the streams and the batches get going
            loaded, loaded_ms = _stops(base, headers, n, "under load")
    if not achieved:
        raise RuntimeError("the load process sent no figures; its log is above")
    result = {
        "benchmark": "stop",
        "machine": machine(),
        "target_p99_ms": TARGET_P99_MS,
        "alone": alone,
        "under_load": {**loaded, "load": {**achieved, "client_nice": args.load_nice}},
    }
    _table(result)
    if args.plot:
        plot(result, {"alone": alone_ms, "under load": loaded_ms}, args.plot)
        _progress(f"plot in {args.plot}")
    return result


@contextlib.contextmanager
def _target(args: argparse.Namespace):
    """``(base URL, headers)`` of the service to measure."""
    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    if args.url:
        yield args.url.rstrip("/"), headers
        return
    from app.commands.bench.service import serve_child
    from robot.sim.process import sim_rig

    host, port = args.host or "127.0.0.90", args.port or 1390
    _progress(f"starting the simulated rig on {host}:{port} and pickpoint serve (~30 s)")
    with sim_rig(args.scenario, host=host, port=port), serve_child(host, port) as base:
        yield base, headers


def _stops(base: str, headers: dict, n: int, label: str) -> tuple[dict, np.ndarray]:
    import httpx2 as httpx

    times, probes, failures = [], [], 0
    with httpx.Client(base_url=base, timeout=30, headers=headers) as client:
        client.post("/api/v1/stop")  # the connection made, the route warm
        for k in range(n):
            t0 = time.perf_counter()
            r = client.post("/api/v1/stop")
            times.append(time.perf_counter() - t0)
            failures += r.status_code != 200
            # the same path answered by the router alone (405), on the event loop: how long a
            # request waits there, without the halt the stop itself waits for
            t0 = time.perf_counter()
            client.request("OPTIONS", "/api/v1/stop")
            probes.append(time.perf_counter() - t0)
            if (k + 1) % 50 == 0 or k + 1 == n:
                _progress(
                    f"stop {label}: {k + 1}/{n}, median {statistics.median(times) * 1e3:.1f} ms"
                )
            time.sleep(PERIOD_S)
    ms = np.asarray(times) * 1e3
    return {
        "n": n,
        **_figures(ms),
        "not_200": failures,
        "meets_target": bool(np.percentile(ms, 99) <= TARGET_P99_MS),
        "loop_probe": _figures(np.asarray(probes) * 1e3),
    }, ms


def plot(result: dict, samples: dict[str, np.ndarray], path: str) -> None:
    """Each phase's stop times as a distribution (the share of stops answered within t), the
    target marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, ms in samples.items():
        ms = np.sort(ms)
        p99 = np.percentile(ms, 99)
        ax.step(
            ms,
            np.arange(1, len(ms) + 1) / len(ms),
            where="post",
            label=f"{name}: median {np.median(ms):.1f} ms, p99 {p99:.1f} ms",
        )
    ax.axvline(
        TARGET_P99_MS, color="k", ls="--", lw=0.8, label=f"target p99 {TARGET_P99_MS:.0f} ms"
    )
    ax.axhline(0.99, color="grey", ls=":", lw=0.8)
    ax.set_xscale("log")
    ticks = [
        t
        for t in (1, 2, 5, 10, 20, 50, 100, 200, 500)
        if t <= max(map(np.max, samples.values())) * 2
    ]
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("POST /api/v1/stop, ms (log)")
    ax.set_ylabel("share of stops answered")
    ax.set_title(f"pickpoint bench stop on {result['machine']}", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _figures(ms: np.ndarray) -> dict:
    return {
        "median_ms": round(float(np.median(ms)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
        "max_ms": round(float(ms.max()), 2),
    }


class _Load:
    def __init__(self) -> None:
        self.stop, self.lock = threading.Event(), threading.Lock()
        self.localise = self.localise_refused = self.frames = 0  # counted under the lock
        self.streams_open = self.streams_refused = self.body_bytes = 0
        self.started = time.monotonic()

    def figures(self) -> dict:
        s = time.monotonic() - self.started
        return {
            "seconds": round(s, 1),
            "localise_body_bytes": self.body_bytes,
            "localise_per_s": round(self.localise / s, 2),
            "localise_not_200": self.localise_refused,
            "mjpeg_streams": self.streams_open,
            "mjpeg_refused": self.streams_refused,
            "mjpeg_frames_per_s": round(self.frames / s, 1),
        }


@contextlib.contextmanager
def _load(base: str, headers: dict, localisers: int, mjpeg: int, load_nice: int):
    """The load, in a process of its own: its 50-odd client threads must not share the GIL
    with the stops being timed, or the figures are the client's contention, not the service's.
    Yields a dict that holds what the load achieved once the block is left."""
    ctx = multiprocessing.get_context("spawn")
    stop, ready, figures = ctx.Event(), ctx.Event(), ctx.Queue()
    proc = ctx.Process(
        target=_load_process,
        args=(base, headers, localisers, mjpeg, load_nice, stop, ready, figures),
        name="bench-stop-load",
        daemon=True,
    )
    proc.start()
    if not ready.wait(120):
        proc.kill()
        raise RuntimeError("the load did not get going within 120 s (see its log above)")
    achieved: dict = {}
    try:
        yield achieved
    finally:
        stop.set()
        try:  # the process sends its figures when told to stop, then ends its clients
            achieved.update(figures.get(timeout=60 if proc.is_alive() else 1))
        except queue.Empty:
            log.error("the load process sent no figures (exit code %s)", proc.exitcode)
        proc.join(30)
        if proc.is_alive():
            proc.kill()
        _progress(f"load stopped: {achieved or 'no figures'}")


def _load_process(
    base: str,
    headers: dict[str, str],
    localisers: int,
    mjpeg: int,
    load_nice: int,
    stop: EventType,
    ready: EventType,
    figures: multiprocessing.Queue,
) -> None:
    """The load process's body: starts the clients, sets ``ready`` once every stream is open
    and a batch has been answered, runs until ``stop``, reports figures."""
    from app.commands.bench.service import sample_observations
    from app.service.api.schemas import MAX_OBSERVATIONS

    logging.getLogger("httpx2").setLevel(logging.WARNING)
    os.nice(load_nice)
    load = _Load()
    observations = sample_observations(MAX_OBSERVATIONS, 0)
    for o in observations:  # every field an observation without clouds has: the largest body
        o["ray_fix"] = [row[2] for row in o["T_base_fix"][:3]]
        o["ray_eih"] = [row[2] for row in o["T_base_eih"][:3]]
        o["radius"] = 0.035
    body = json.dumps({"method": "analytical_ray", "observations": observations}).encode()
    load.body_bytes = len(body)
    _progress(
        f"load: {localisers} threads posting {len(body) / 1e6:.2f} MB batches, "
        f"{mjpeg} MJPEG clients, in a process of their own"
    )
    threads = [
        threading.Thread(target=_localise, args=(base, headers, body, load), daemon=True)
        for _ in range(localisers)
    ]
    threads += [
        threading.Thread(target=_mjpeg, args=(base, headers, k, load), daemon=True)
        for k in range(mjpeg)
    ]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
        load.streams_open + load.streams_refused >= mjpeg and load.localise >= min(localisers, 1)
    ):
        time.sleep(0.05)
    load.started = time.monotonic()  # the rates count from here
    load.localise = load.frames = 0
    ready.set()
    stop.wait()
    figures.put(load.figures())
    load.stop.set()
    for t in threads:
        t.join(10)


def _localise(base: str, headers: dict, body: bytes, load: _Load) -> None:
    import httpx2 as httpx

    h = {**headers, "Content-Type": "application/json"}
    with httpx.Client(base_url=base, timeout=60, headers=h) as client:
        while not load.stop.is_set():
            try:
                r = client.post("/api/v1/localise", content=body)
            except httpx.TransportError as e:
                log.warning("localise: %s", e)
                continue
            with load.lock:
                load.localise += r.status_code == 200
                load.localise_refused += r.status_code != 200


def _mjpeg(base: str, headers: dict, k: int, load: _Load) -> None:
    import httpx2 as httpx

    camera = ("fixed", "eih")[k % 2]
    url = f"{base}/api/v1/cameras/{camera}/stream.mjpg?annotated=true&quality=70"
    try:
        with httpx.stream("GET", url, timeout=30, headers=headers) as r:
            if r.status_code != 200:
                with load.lock:
                    load.streams_refused += 1
                return
            with load.lock:
                load.streams_open += 1
            for chunk in r.iter_bytes():
                frames = chunk.count(b"Content-Type: image/jpeg")
                if frames:
                    with load.lock:
                        load.frames += frames
                if load.stop.is_set():
                    return
    except httpx.TransportError as e:
        log.warning("mjpeg client %d: %s", k, e)


def _progress(text: str) -> None:
    print(f"bench stop: {text}", file=sys.stderr, flush=True)


def _table(result: dict) -> None:
    print(f"POST /api/v1/stop on {result['machine']} (target p99 ≤ {TARGET_P99_MS:.0f} ms)")
    print(f"{'phase':<12}{'n':>6}{'median ms':>11}{'p99 ms':>9}{'max ms':>9}{'not 200':>9}  target")
    for name, key in (("alone", "alone"), ("under load", "under_load")):
        r = result[key]
        ok = "met" if r["meets_target"] else "MISSED"
        print(
            f"{name:<12}{r['n']:>6}{r['median_ms']:>11.2f}{r['p99_ms']:>9.2f}{r['max_ms']:>9.2f}"
            f"{r['not_200']:>9}  {ok}"
        )
        q = r["loop_probe"]
        print(
            f"{'  loop probe':<12}{r['n']:>6}{q['median_ms']:>11.2f}{q['p99_ms']:>9.2f}"
            f"{q['max_ms']:>9.2f}  (OPTIONS /stop: 405 from the router, no halt)"
        )
    load = result["under_load"]["load"]
    print(
        f"load: {load['localise_per_s']} /localise per s "
        f"({load['localise_body_bytes'] / 1e6:.2f} MB each), "
        f"{load['mjpeg_streams']} MJPEG streams ({load['mjpeg_refused']} refused), "
        f"{load['mjpeg_frames_per_s']} frames/s over all; the load's clients at nice "
        f"{load['client_nice']}",
        flush=True,
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options only this benchmark reads (``pickpoint bench`` registers them)."""
    p.add_argument("--url", help="stop: measure the service here instead of starting one")
    p.add_argument("--token", help="stop: an operator token for --url's service")
    p.add_argument("--localisers", type=int, default=3, help="stop: /localise load threads")
    p.add_argument("--mjpeg", type=int, default=50, help="stop: MJPEG clients under load")
    p.add_argument(
        "--load-nice",
        type=int,
        default=10,
        choices=range(20),
        metavar="0-19",
        help="stop: the load process's niceness (it stands for other machines; 0: the service's)",
    )
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="stop: the two phases' distribution; detector: AP50 and recall per scenario",
    )
