"""``POST /localise`` in a process of its own for large batches (app.service.api.localise_worker):
the same answers as the inline path, the same 422s, and a worker killed between batches or in the
middle of one answered with a 503 that says so, never a hang, and replaced."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.commands.bench.service import sample_observations
from app.service.api.localise_worker import INLINE_MAX_BYTES
from app.service.main import create_app
from tests.fixtures.service import make_settings

BATCH = 800  # ~0.45 MB of JSON: past INLINE_MAX_BYTES, goes to the worker


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    app = create_app(make_settings(tmp_path_factory.mktemp("worker")))
    with TestClient(app, base_url="http://127.0.0.1") as client:
        yield client, app.state.localise


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def test_a_large_batch_in_the_worker_answers_as_small_ones_inline(served):
    client, worker = served
    observations = sample_observations(BATCH, 7)
    body = {"method": "analytical_ray", "observations": observations}
    big = client.post("/api/v1/localise", json=body)
    assert big.status_code == 200, big.text
    assert len(big.request.content) > INLINE_MAX_BYTES
    assert worker.warm().result(60) != os.getpid()  # a worker process ran it
    inline = []
    for k in range(0, BATCH, 50):
        part = {"method": "analytical_ray", "observations": observations[k : k + 50]}
        r = client.post("/api/v1/localise", json=part)
        assert len(r.request.content) <= INLINE_MAX_BYTES and r.status_code == 200
        inline += r.json()["results"]
    assert big.json()["results"] == inline  # the same numbers, to the last digit


def test_a_bad_large_batch_gets_the_same_small_422_as_inline(served):
    client, _ = served
    observations = sample_observations(BATCH, 8)
    observations[613]["T_base_fix"] = "x" * 5000
    r = client.post("/api/v1/localise", json={"method": "sphere_fit", "observations": observations})
    assert r.status_code == 422
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "observations", 613, "T_base_fix"]
    assert len(err["input"]) <= 201  # cut in the worker, as the handler cuts it
    unknown = client.post(
        "/api/v1/localise", json={"method": "nonsense", "observations": observations}
    )
    assert unknown.status_code == 422 and unknown.json()["detail"][0]["loc"] == ["body", "method"]


def test_a_worker_killed_between_batches_is_replaced_and_the_next_batch_answered(served):
    client, worker = served
    pid = worker.warm().result(60)
    os.kill(pid, signal.SIGKILL)
    time.sleep(0.5)  # the pool notices its process is gone
    body = {"method": "analytical_ray", "observations": sample_observations(BATCH, 9)}
    r = client.post("/api/v1/localise", json=body)
    assert r.status_code == 200, r.text
    assert worker.warm().result(60) not in (pid, None)


def test_a_worker_killed_mid_batch_answers_503_and_the_next_batch_works(served):
    client, worker = served
    pid = worker.warm().result(60)
    body = {"method": "sphere_fit", "observations": sample_observations(1000, 10)}
    replies = []
    sender = threading.Thread(
        target=lambda: replies.append(client.post("/api/v1/localise", json=body))
    )
    idle = _cpu_ticks(pid)
    sender.start()
    deadline = time.monotonic() + 30
    while _cpu_ticks(pid) < idle + 2 and time.monotonic() < deadline:  # it is computing ours
        time.sleep(0.002)
    os.kill(pid, signal.SIGKILL)
    sender.join(60)
    assert not sender.is_alive(), "the request hung on a dead worker"
    (r,) = replies
    assert r.status_code == 503 and "died while computing this batch" in r.json()["detail"]
    again = client.post("/api/v1/localise", json=body)
    assert again.status_code == 200 and len(again.json()["results"]) == 1000


ORPHAN = """
import sys, time
from app.service.api.localise_worker import LocaliseWorker
from localisation.registry import MethodRegistry
worker = LocaliseWorker(MethodRegistry(sys.argv[1], ["analytical_ray"]))
print(worker.warm().result(timeout=60), flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"  # (a zombie has ended; init reaps it)


def test_the_worker_of_a_service_killed_outright_ends_with_it(tmp_path):
    """``kill -9`` closes no pool: the worker must see its parent gone and end by itself."""
    import subprocess
    import sys

    parent = subprocess.Popen(
        [sys.executable, "-c", ORPHAN, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        worker_pid = int(parent.stdout.readline())
        assert _alive(worker_pid)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        end = time.monotonic() + 10
        while _alive(worker_pid) and time.monotonic() < end:
            time.sleep(0.1)
        assert not _alive(worker_pid), f"worker {worker_pid} outlived its service"
    finally:
        parent.kill()
        parent.wait(10)


def test_a_worker_whose_service_died_before_it_started_ends_too(tmp_path):
    """The service may die while its worker is still importing: by then the worker's parent
    is already init, so the worker is told the service's pid rather than asking for its
    parent (here the worker's parent, the test, lives on: only the pid it is told is gone)."""
    import subprocess
    import sys

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait(10)  # a service that has ended
    code = (
        "import time; from app.service.api.localise_worker import _start_worker; "
        f"_start_worker({str(tmp_path)!r}, ['analytical_ray'], {gone.pid}); time.sleep(30)"
    )
    worker = subprocess.Popen([sys.executable, "-c", code])
    try:
        assert worker.wait(10) == 0  # it ended by itself, long before its 30 s
    finally:
        worker.kill()
        worker.wait(10)
