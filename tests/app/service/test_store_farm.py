"""The store shared by cells, on both engines (``db_url``): each row carries its cell, reads
filter by it, a cell's start cleans up only its own, an attempt's key makes its write
idempotent, data set names are per cell, the farm's migration gives existing rows the migrating
cell, and concurrent writers from several cells lose and duplicate nothing. On PostgreSQL, the
ordered write queue keeps writes while the database refuses connections and writes them, in
order, once it takes them again."""

from __future__ import annotations

import datetime as dt
import threading
import time
import uuid

from alembic import command
from sqlalchemy import func, select, text

from app.service.store import AttemptFilter, Store
from app.service.store.db import alembic_config, make_engine
from app.service.store.models import Attempt, DatasetRecord, Job, ServiceSession
from app.service.store.writes import WriteQueue

T0 = dt.datetime(2026, 6, 1, 8, 0, tzinfo=dt.UTC)


def test_rows_carry_their_cell_and_reads_filter_by_it(db_url):
    a, b = Store.open(db_url, cell="a"), Store.open(db_url, cell="b")
    ja, jb = a.create_job(method="lr"), b.create_job(method="lr")
    assert (ja.cell, jb.cell) == ("a", "b") and ja.id != jb.id
    a.record_attempt(method="lr", outcome="picked", job_id=ja.id, started_at=T0)
    b.record_attempt(method="lr", outcome="missed_grasp", job_id=jb.id, started_at=T0)
    assert [x.cell for x in a.list_attempts()] == ["a", "b"]  # reads see the farm
    assert [x.outcome for x in a.list_attempts(AttemptFilter(cell="b"))] == ["missed_grasp"]
    assert [j.id for j in b.list_jobs(cell="a")] == [ja.id]
    assert len(b.list_jobs()) == 2
    with a.session() as s:
        sid = a.start_session(version="t", rig="none")
        assert s.get(ServiceSession, sid).cell == "a"
    a.close()
    b.close()


def test_a_cells_start_closes_only_its_own_interrupted_work(db_url):
    a, b = Store.open(db_url, cell="a"), Store.open(db_url, cell="b")
    a_old, b_now = (
        a.start_session(version="t", rig="none"),
        b.start_session(version="t", rig="none"),
    )
    a_job = a.create_job(method="lr", session_id=a_old)
    b_job = b.create_job(method="lr", session_id=b_now)
    b.update_job(b_job.id, status="running")
    a.record_attempt(method="lr", outcome="started", session_id=a_old, job_id=a_job.id)
    b.record_attempt(method="lr", outcome="started", session_id=b_now, job_id=b_job.id)
    a_new = a.start_session(version="t", rig="none")  # cell a restarts
    assert a.close_interrupted(a_new) == (1, 1)
    assert a.get_job(a_job.id).status == "failed"
    assert b.get_job(b_job.id).status == "running"  # b is running it now: not a's to close
    outcomes = {x.cell: x.outcome for x in a.list_attempts()}
    assert outcomes == {"a": "interrupted", "b": "started"}
    a.close()
    b.close()


def test_an_attempt_recorded_twice_under_its_key_is_stored_once(db_url):
    store = Store.open(db_url, cell="a")
    key = uuid.uuid4().hex
    first = store.record_attempt(method="lr", outcome="started", detail={"key": key})
    again = store.record_attempt(method="lr", outcome="started", detail={"key": key})
    assert again.id == first.id and len(store.list_attempts()) == 1
    store.record_attempt(method="lr", outcome="started")  # no key: a row each time
    store.record_attempt(method="lr", outcome="started")
    assert len(store.list_attempts()) == 3
    store.close()


def test_a_data_set_name_is_per_cell(db_url):
    a, b = Store.open(db_url, cell="a"), Store.open(db_url, cell="b")
    ia = a.upsert_dataset(name="default", path="/a", n_samples=1, scenario=None, meta={})
    ib = b.upsert_dataset(name="default", path="/b", n_samples=2, scenario=None, meta={})
    assert ia != ib
    assert a.upsert_dataset(name="default", path="/a2", n_samples=3, scenario=None, meta={}) == ia
    with a.session() as s:
        rows = {r.cell: (r.path, r.n_samples) for r in s.scalars(select(DatasetRecord))}
    assert rows == {"a": ("/a2", 3), "b": ("/b", 2)}
    assert a.record_model(method="lr", path="/m", n_samples=1).cell == "a"
    a.close()
    b.close()


def test_the_farm_migration_gives_existing_rows_the_migrating_cell(db_url):
    engine = make_engine(db_url)
    cfg = alembic_config()
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "0001")  # a store from before the farm
        conn.execute(
            text(
                "INSERT INTO jobs (created_at, status, method, request) VALUES "
                "(:t, 'done', 'lr', '{}')"
            ),
            {"t": T0},
        )
        conn.execute(
            text(
                "INSERT INTO attempts (method, outcome, started_at, detail) VALUES "
                "('lr', 'picked', :t, '{}')"
            ),
            {"t": T0},
        )
    engine.dispose()
    store = Store.open(db_url, cell="old-cell")
    assert [x.cell for x in store.list_attempts()] == ["old-cell"]
    assert [j.cell for j in store.list_jobs()] == ["old-cell"]
    assert store.list_attempts()[0].key is None
    store.close()


def test_concurrent_writers_of_several_cells_lose_and_duplicate_nothing(db_url):
    cells, threads_per_cell, per_thread = ("a", "b", "c"), 3, 25
    stores = {c: Store.open(db_url, cell=c) for c in cells}
    errors = []

    def write(store: Store) -> None:
        try:
            job = store.create_job(method="lr")
            for _ in range(per_thread):
                row = store.record_attempt(
                    method="lr", outcome="started", job_id=job.id, detail={"key": uuid.uuid4().hex}
                )
                store.finish_attempt(row.id, outcome="picked", finished_at=dt.datetime.now(dt.UTC))
            store.update_job(job.id, status="done")
        except Exception as e:  # reported below, with the others
            errors.append(e)

    threads = [
        threading.Thread(target=write, args=(stores[c],))
        for c in cells
        for _ in range(threads_per_cell)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors
    with stores["a"].session() as s:
        for c in cells:
            n = s.scalar(select(func.count()).where(Attempt.cell == c, Attempt.outcome == "picked"))
            assert n == threads_per_cell * per_thread
            assert s.scalar(select(func.count()).where(Job.cell == c, Job.status == "done")) == 3
        total = s.scalar(select(func.count(Attempt.id)))
        assert total == s.scalar(select(func.count(func.distinct(Attempt.key))))
        assert total == len(cells) * threads_per_cell * per_thread
    for store in stores.values():
        store.close()


def test_writes_wait_while_postgresql_refuses_and_go_through_in_order(pg_server, pg_url):
    store = Store.open(pg_url, cell="a")
    name = pg_url.rsplit("/", 1)[1]
    queue = WriteQueue(retry_every=0.05)
    try:
        with pg_server.admin() as admin:  # the database refuses every connection
            admin.execute(f'ALTER DATABASE "{name}" ALLOW_CONNECTIONS false')
            admin.execute(
                "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = %s",
                (name,),
            )
        keys = [uuid.uuid4().hex for _ in range(5)]
        for i, key in enumerate(keys):
            write = lambda k=key, i=i: store.record_attempt(  # noqa: E731
                method="lr", outcome="picked", fruit_id=i, detail={"key": k}
            )
            assert not queue.submit(f"attempt {i}", write)  # kept: the database refused
        assert queue.waiting == 5 and "not currently accepting connections" in queue.problem
        with pg_server.admin() as admin:
            admin.execute(f'ALTER DATABASE "{name}" ALLOW_CONNECTIONS true')
        deadline = time.monotonic() + 20
        while queue.waiting and time.monotonic() < deadline:
            time.sleep(0.05)
        assert queue.waiting == 0 and queue.problem is None
        rows = store.list_attempts()
        assert [r.fruit_id for r in rows] == [0, 1, 2, 3, 4]  # in order, each once
        assert [r.key for r in rows] == keys
        assert sorted(r.id for r in rows) == [r.id for r in rows]
    finally:
        queue.close()
        store.close()


def test_the_farm_migration_goes_down_and_up_again(db_url):
    store = Store.open(db_url, cell="a")
    store.upsert_dataset(name="default", path="/a", n_samples=1, scenario=None, meta={})
    cfg = alembic_config()
    with store.engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, "0001")
        columns = list(conn.execute(text("SELECT * FROM datasets")).keys())
        assert "cell" not in columns and "name" in columns
    store.close()
    again = Store.open(db_url, cell="b")
    assert again.upsert_dataset(name="default", path="/b", n_samples=2, scenario=None, meta={})
    with again.session() as s:
        assert [(r.cell, r.path) for r in s.scalars(select(DatasetRecord))] == [("b", "/b")]
    again.close()
