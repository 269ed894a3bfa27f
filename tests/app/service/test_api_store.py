"""The store (migrations, WAL, repository) and GET /harvests over it, JSON and CSV, on both
engines: SQLite and a real PostgreSQL server (``db_url``, tests/app/service/conftest.py)."""

from __future__ import annotations

import csv
import datetime as dt
import io
import sqlite3

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from app.service.store import AttemptFilter, NotFound, Store
from app.service.store.models import Base
from tests.fixtures.service import offline_client

T0 = dt.datetime(2026, 6, 1, 8, 0, tzinfo=dt.UTC)


def test_migrations_build_exactly_the_models_schema(db_url, tmp_path):
    store = Store.open(db_url)
    with store.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == [], f"models and migrations differ (add an Alembic revision): {diff}"
    Store.open(db_url).close()  # a second start finds it current
    if db_url.startswith("sqlite"):
        path = tmp_path / "pickpoint.db"
        assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone() == ("wal",)
    store.close()


@pytest.fixture
def store(db_url):
    s = Store.open(db_url)
    yield s
    s.close()


def test_attempts_round_trip_with_error_and_filters(store):
    session = store.start_session(version="t", rig="sim", scenario="default", seed=1)
    job = store.create_job(method="analytical", request={"fruit": "all"}, session_id=session)
    assert store.update_job(job.id, status="running").started_at is not None
    for k, (method, outcome) in enumerate(
        [("analytical", "picked"), ("adaboost", "missed"), ("analytical", "dropped")]
    ):
        store.record_attempt(
            method=method,
            outcome=outcome,
            g=[0.5, 0.0, 0.5],
            truth=[0.5, 0.003, 0.496],
            job_id=job.id,
            session_id=session,
            fruit_id=k,
            started_at=T0 + dt.timedelta(minutes=k),
            finished_at=T0 + dt.timedelta(minutes=k, seconds=9),
        )
    done = store.update_job(job.id, status="done")
    assert done.finished_at is not None and store.get_job(job.id).status == "done"
    rows = store.list_attempts()
    assert [a.fruit_id for a in rows] == [0, 1, 2]
    assert rows[0].error_mm == pytest.approx(5.0)
    assert rows[0].duration_s == pytest.approx(9.0)
    assert rows[0].started_at == T0 and rows[0].started_at.tzinfo is not None
    assert [a.fruit_id for a in store.list_attempts(AttemptFilter(method="analytical"))] == [0, 2]
    assert [a.fruit_id for a in store.list_attempts(AttemptFilter(outcome="missed"))] == [1]
    window = AttemptFilter(since=T0 + dt.timedelta(minutes=1), until=T0 + dt.timedelta(minutes=2))
    assert [a.fruit_id for a in store.list_attempts(window)] == [1]


def test_store_refuses_what_it_cannot_hold(store):
    with pytest.raises(ValueError, match="3 finite coordinates"):
        store.record_attempt(method="lr", outcome="picked", g=[0.5, 0.0])
    with pytest.raises(ValueError, match="naive datetime"):
        store.record_attempt(method="lr", outcome="picked", started_at=dt.datetime(2026, 1, 1))
    with pytest.raises(ValueError, match="unknown job status"):
        store.update_job(store.create_job(method="lr").id, status="maybe")
    with pytest.raises(NotFound, match="no job 99"):
        store.get_job(99)


def test_harvests_endpoint_filters_and_writes_csv(tmp_path, db_url):
    store = Store.open(db_url)
    store.record_attempt(method="analytical", outcome="picked", g=[0.5, 0, 0.5], started_at=T0)
    store.record_attempt(
        method="lr", outcome="missed", started_at=T0 + dt.timedelta(hours=1), detail={"why": "x"}
    )
    store.close()
    with offline_client(tmp_path, database_url=db_url) as c:
        body = c.get("/api/v1/harvests").json()
        assert body["count"] == 2
        assert body["attempts"][0]["g"] == [0.5, 0.0, 0.5]
        assert body["attempts"][1]["g"] is None and body["attempts"][1]["detail"] == {"why": "x"}
        assert c.get("/api/v1/harvests", params={"method": "lr"}).json()["count"] == 1
        since = (T0 + dt.timedelta(minutes=30)).isoformat()
        r = c.get("/api/v1/harvests", params={"since": since})
        assert [a["method"] for a in r.json()["attempts"]] == ["lr"]
        naive = c.get("/api/v1/harvests", params={"until": "2026-06-01T08:30:00"}).json()
        assert [a["method"] for a in naive["attempts"]] == ["analytical"]  # naive = UTC
        r = c.get("/api/v1/harvests", params={"format": "csv", "outcome": "picked"})
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
        rows = list(csv.DictReader(io.StringIO(r.text)))
        assert len(rows) == 1
        assert rows[0]["method"] == "analytical" and float(rows[0]["g_z"]) == 0.5
        assert rows[0]["started_at"] == T0.isoformat() and rows[0]["truth_x"] == ""
        assert c.get("/api/v1/harvests", params={"since": "yesterday"}).status_code == 422
        assert c.get("/api/v1/harvests", params={"format": "xml"}).status_code == 422
