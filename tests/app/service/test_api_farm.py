"""The farm-wide API on one shared store, on both engines: ``?cell=`` on ``GET /harvests``,
``/harvests/counts`` and ``/harvest/jobs``, the refusal of unknown filters, and
``GET /farm/cells`` (heartbeats, today's counts, success rate, median cycle)."""

from __future__ import annotations

import csv
import datetime as dt
import io

import pytest

from app.service.store import Store
from app.service.store.farm import beat
from app.service.store.models import utcnow
from tests.fixtures.service import offline_client


def _fill(db_url: str) -> None:
    """Two other cells' history: north (2 picked, 1 missed today, 1 picked yesterday), south
    (1 dropped today, no heartbeat)."""
    now = utcnow()
    day = now.replace(hour=0, minute=0, second=0, microsecond=0)
    t = max(day + dt.timedelta(seconds=1), now - dt.timedelta(minutes=10))
    north, south = Store.open(db_url, cell="north"), Store.open(db_url, cell="south")
    job = north.create_job(method="analytical")
    north.update_job(job.id, status="done")
    for k, (outcome, secs) in enumerate([("picked", 10), ("missed_grasp", 20), ("picked", 30)]):
        north.record_attempt(
            method="analytical",
            outcome=outcome,
            job_id=job.id,
            started_at=t + dt.timedelta(seconds=k),
            finished_at=t + dt.timedelta(seconds=k + secs),
        )
    north.record_attempt(method="lr", outcome="picked", started_at=day - dt.timedelta(hours=2))
    south.record_attempt(method="lr", outcome="dropped", started_at=t)
    beat(north, state="idle", version="t", rig="sim", url="http://10.0.0.7:8000",
         session_id=None, started_at=now)  # fmt: skip
    north.close()
    south.close()


@pytest.fixture
def farm(tmp_path, db_url):
    _fill(db_url)
    with offline_client(tmp_path, database_url=db_url, cell_id="here") as c:
        yield c


def test_cell_filters_on_harvests_counts_and_jobs(farm):
    c = farm
    everything = c.get("/api/v1/harvests").json()
    assert everything["count"] == 5
    assert {a["cell"] for a in everything["attempts"]} == {"north", "south"}
    north = c.get("/api/v1/harvests", params={"cell": "north"}).json()
    assert north["count"] == 4 and {a["cell"] for a in north["attempts"]} == {"north"}
    rows = list(csv.DictReader(io.StringIO(c.get("/api/v1/harvests?cell=south&format=csv").text)))
    assert [(r["cell"], r["outcome"]) for r in rows] == [("south", "dropped")]

    counts = c.get("/api/v1/harvests/counts").json()
    assert counts["total"] == 5
    got = {(x["cell"], x["method"], x["outcome"]): x["count"] for x in counts["counts"]}
    assert got[("north", "analytical", "picked")] == 2 and got[("south", "lr", "dropped")] == 1
    assert c.get("/api/v1/harvests/counts", params={"cell": "south"}).json()["total"] == 1

    jobs = c.get("/api/v1/harvest/jobs").json()
    assert jobs["count"] == 1 and jobs["jobs"][0]["cell"] == "north"
    assert jobs["by_status"] == {"done": 1}
    assert len(jobs["jobs"][0]["attempts"]) == 3
    assert c.get("/api/v1/harvest/jobs", params={"cell": "south"}).json()["count"] == 0
    assert c.get("/api/v1/harvest/jobs", params={"status": "running"}).json()["count"] == 0
    job_id = jobs["jobs"][0]["id"]
    assert c.get(f"/api/v1/harvest/jobs/{job_id}").json()["cell"] == "north"


@pytest.mark.parametrize(
    ("url", "status", "says"),
    [
        ("/api/v1/harvests?cel=north", 422, "unknown query parameter(s) cel"),
        ("/api/v1/harvests/counts?methodd=lr", 422, "methodd"),
        ("/api/v1/harvest/jobs?state=done", 422, "state"),
        ("/api/v1/farm/cells?cell=north", 422, "this route takes: none"),
        ("/api/v1/harvests?cell=east", 404, "no cell 'east' in the store; cells: here, north"),
        ("/api/v1/harvest/jobs?cell=east", 404, "no cell 'east'"),
        ("/api/v1/harvests?cell=a%2Fb", 422, "pattern"),
        ("/api/v1/harvest/jobs?status=maybe", 422, "pattern"),
    ],
)
def test_unknown_filters_are_refused_with_a_message(farm, url, status, says):
    r = farm.get(url)
    assert r.status_code == status, r.text
    assert says in r.text


def test_farm_cells_lists_every_cell_with_todays_figures(farm):
    body = farm.get("/api/v1/farm/cells").json()
    cells = {c["cell"]: c for c in body["cells"]}
    assert list(cells) == ["here", "north", "south"]
    here, north, south = cells["here"], cells["north"], cells["south"]
    assert here["this"] and here["online"] and here["state"] == "idle" and here["rig"] == "none"
    assert not north["this"] and north["url"] == "http://10.0.0.7:8000"
    assert north["online"] and north["state"] == "idle"
    assert (north["picked_today"], north["failed_today"]) == (2, 1)  # yesterday's left out
    assert north["success_rate"] == pytest.approx(2 / 3)
    assert north["median_cycle_s"] == pytest.approx(20.0)
    assert north["last_outcome"] == "picked"
    assert south["state"] == "unknown" and not south["online"] and south["url"] is None
    assert (south["picked_today"], south["failed_today"], south["success_rate"]) == (0, 1, 0.0)
    assert here["picked_today"] == 0 and here["success_rate"] is None
