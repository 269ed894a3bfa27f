"""Three cells, one PostgreSQL database: three ``pickpoint serve`` (``RIG=none``) on loopback
ports with distinct cell ids, started together on one fresh database (they migrate it at once),
and three harness processes (tests/fixtures/farm_cell.py: the service's JobManager on franky
stand-ins) writing harvest jobs and attempts into it concurrently, as those cells. Then the
counts: every job and attempt stored exactly once (no key twice, none missing), each cell's
through ``?cell=``, and ``GET /farm/cells`` of any one cell lists all three online. Marked
slow (about a minute on the 2-core VM): ``pytest -m slow``."""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx2 as httpx
import pytest
from sqlalchemy import func, select

from app.service.store import Store
from app.service.store.farm import farm_cells
from app.service.store.models import Attempt, Job
from tests.fixtures.service import free_port

pytestmark = pytest.mark.slow

CELLS = ("row-a", "row-b", "row-c")
JOBS = 8  # per cell; two attempts each (the stand-in scan finds two fruit)
ROOT = Path(__file__).resolve().parents[3]
PIPES = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}


def _serve(tmp: Path, url: str, cell: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    d = tmp / cell
    env = {
        **os.environ,
        "PICKPOINT_RIG": "none",
        "PICKPOINT_PORT": str(port),
        "PICKPOINT_DATABASE_URL": url,
        "PICKPOINT_CELL_ID": cell,
        "PICKPOINT_CELL_URL": base,
        "PICKPOINT_SCENE": "false",
        "PICKPOINT_RECORD": "false",
        **{f"PICKPOINT_{k}_DIR": str(d / k.lower()) for k in ("RECORDINGS", "CALIBRATION",
                                                              "DATASETS", "MODELS", "LOG")},
    }  # fmt: skip
    d.mkdir()
    log = (d / "serve.log").open("w")
    exe = Path(sys.executable).with_name("pickpoint")
    proc = subprocess.Popen([str(exe), "serve"], cwd=d, env=env, stdout=log, stderr=log)
    return proc, base


def _wait_healthy(base: str, proc: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"pickpoint serve exited: {log.read_text()[-3000:]}"
        try:
            if httpx.get(f"{base}/api/v1/health", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.3)
    raise AssertionError(f"{base} never answered: {log.read_text()[-3000:]}")


def test_three_cells_write_concurrently_into_one_database(tmp_path, pg_url):
    serves = {cell: _serve(tmp_path, pg_url, cell) for cell in CELLS}
    try:
        for cell, (proc, base) in serves.items():
            _wait_healthy(base, proc, tmp_path / cell / "serve.log")
        harness = [sys.executable, "-m", "tests.fixtures.farm_cell", pg_url]
        writers = {
            cell: subprocess.Popen([*harness, cell, str(JOBS)], cwd=ROOT, **PIPES) for cell in CELLS
        }
        reports = {}
        for cell, w in writers.items():
            out, err = w.communicate(timeout=240)
            assert w.returncode == 0, err[-3000:]
            reports[cell] = json.loads(out.strip().splitlines()[-1])

        # the database: each cell's jobs and attempts, once each
        store = Store.open(pg_url, cell="auditor")
        with store.session() as s:
            for cell in CELLS:
                assert reports[cell]["writes_waiting"] == 0
                jobs = s.scalars(select(Job).where(Job.cell == cell)).all()
                assert sorted(j.id for j in jobs) == sorted(reports[cell]["jobs"])
                assert {j.status for j in jobs} == {"done"}
                keys = s.scalars(select(Attempt.key).where(Attempt.cell == cell)).all()
                assert len(keys) == 2 * JOBS and None not in keys
                outcomes = s.scalars(select(Attempt.outcome).where(Attempt.cell == cell)).all()
                assert set(outcomes) == {"picked"}  # every one finished, none left "started"
            n_keys = s.scalar(select(func.count(func.distinct(Attempt.key))))
            assert n_keys == s.scalar(select(func.count(Attempt.id))) == 3 * 2 * JOBS
        store.close()

        # the API of each cell sees the farm; ?cell= selects one
        for cell, (_, base) in serves.items():
            r = httpx.get(f"{base}/api/v1/harvests", params={"limit": 10_000}, timeout=10)
            assert r.json()["count"] == 3 * 2 * JOBS
            mine = httpx.get(f"{base}/api/v1/harvests", params={"cell": cell}, timeout=10).json()
            assert mine["count"] == 2 * JOBS and {a["cell"] for a in mine["attempts"]} == {cell}
            counts = httpx.get(f"{base}/api/v1/harvests/counts", timeout=10).json()
            assert counts["total"] == 3 * 2 * JOBS
            jobs = httpx.get(f"{base}/api/v1/harvest/jobs", params={"cell": cell}, timeout=10)
            assert jobs.json()["by_status"] == {"done": JOBS}
        farm = httpx.get(f"{serves['row-b'][1]}/api/v1/farm/cells", timeout=10).json()
        listed = {c["cell"]: c for c in farm["cells"]}
        assert set(listed) == set(CELLS)
        for cell, (_, base) in serves.items():
            c = listed[cell]
            assert c["online"] and c["url"] == base and c["this"] == (cell == "row-b")
            assert c["picked_today"] == 2 * JOBS and c["failed_today"] == 0
            assert c["success_rate"] == 1.0 and c["median_cycle_s"] is not None
    finally:
        for proc, _ in serves.values():
            proc.send_signal(signal.SIGINT)
        for proc, _ in serves.values():
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()

    # a cell that stops says so: the farm page shows it offline (from the store alone)
    store = Store.open(pg_url, cell="auditor")
    day_start = dt.datetime.fromisoformat(farm["day_start"])
    cells = {c.cell: c for c in farm_cells(store, day_start=day_start)}
    store.close()
    assert all(cells[c].state == "offline" and not cells[c].online for c in CELLS)
