"""The store failing under a harvest job, for real: a SQLite database locked by another
connection, and one on a full disk (a tmpfs filled to the last byte), at job creation, job
update and attempt record. The motion lock is always released, nothing moves after a write that
must come first has failed, what waits is retried in order once the database is back, and the
counts of stored records show nothing lost. The job runs the real JobManager and controller on
in-memory franky stand-ins (tests/fixtures/fake_franky.py)."""

from __future__ import annotations

import contextlib
import sqlite3
import threading
import time
from types import SimpleNamespace

import pytest

from app.harvest.config import HarvestConfig
from app.service.events import EventBus
from app.service.harvest_jobs import JobManager, StoreUnavailable
from app.service.store import AttemptFilter, Store
from tests.fixtures.fake_franky import CentreMethods, fake_cell, scripted_controller
from tests.fixtures.small_disk import small_disk


@pytest.fixture
def short_busy(monkeypatch):
    monkeypatch.setattr("app.service.store.db.SQLITE_BUSY_TIMEOUT_MS", 100)


def _manager(db_path):
    store = Store.open(f"sqlite:///{db_path}")
    cell = fake_cell()
    runtime = SimpleNamespace(
        store=store,
        events=EventBus(),
        methods=CentreMethods(),
        session_id=store.start_session(version="test", rig="none"),
        motion_lock=threading.Lock(),
    )
    jm = JobManager(
        cell=cell,
        **vars(runtime),
        layout=scripted_controller(cell, None).layout,
        detector=None,
        config=HarvestConfig(radius=0.035),
        latest=lambda: None,
    )
    jm.controller = scripted_controller(cell, jm._on_event)
    return jm, runtime, cell


@contextlib.contextmanager
def locked(db_path):
    """Another connection holds the write lock (as another process would)."""
    con = sqlite3.connect(db_path, timeout=0.1, isolation_level=None, check_same_thread=False)
    con.execute("BEGIN EXCLUSIVE")
    try:
        yield
    finally:
        con.execute("ROLLBACK")
        con.close()


class LockAfter:
    """Wraps a callable so that the database locks (another connection takes the write lock)
    the first time it returns; ``release()`` gives the database back."""

    def __init__(self, db_path):
        self.db_path, self._held, self.locked = db_path, contextlib.ExitStack(), False

    def after(self, fn):
        def wrapped(*a, **kw):
            out = fn(*a, **kw)
            if not self.locked:
                self._held.enter_context(locked(self.db_path))
                self.locked = True
            return out

        return wrapped

    def release(self):
        self._held.close()


def _wait(jm, timeout=20):
    end = time.monotonic() + timeout
    while jm.running:
        assert time.monotonic() < end, "the job did not end"
        time.sleep(0.01)


def _drained(jm, timeout=10):
    """Wait until every write kept for a retry has gone through."""
    end = time.monotonic() + timeout
    while jm.writes.waiting:
        assert time.monotonic() < end, jm.writes.problem
        time.sleep(0.05)


def _targeted(cell):
    return [m for _, m, _ in cell.arm.robot.moves if m.target is not None]


def test_locked_at_job_creation_refuses_the_job_and_keeps_the_lock_free(tmp_path, short_busy):
    jm, runtime, cell = _manager(tmp_path / "db.sqlite")
    with locked(tmp_path / "db.sqlite"), pytest.raises(StoreUnavailable, match="locked"):
        jm.submit("centre", None)
    assert not runtime.motion_lock.locked() and _targeted(cell) == []
    job = jm.submit("centre", None)  # the database is back: the next job runs
    _wait(jm)
    assert runtime.store.get_job(job).status == "done"
    jm.close()


def test_locked_at_job_update_fails_the_job_before_it_moves(tmp_path, short_busy):
    db = tmp_path / "db.sqlite"
    jm, runtime, cell = _manager(db)
    lock = LockAfter(db)  # the database locks between the job's creation and start
    runtime.store.create_job = lock.after(runtime.store.create_job)
    job = jm.submit("centre", None)
    _wait(jm)
    assert not runtime.motion_lock.locked() and _targeted(cell) == []
    assert jm.writes.problem and "job" in jm.writes.problem  # /health shows this
    lock.release()  # the database is back
    _drained(jm)
    row = runtime.store.get_job(job)
    assert row.status == "failed" and "store cannot start the job" in row.error
    assert jm.writes.problem is None
    jm.close()


def test_locked_at_attempt_start_keeps_the_arm_still(tmp_path, short_busy):
    db = tmp_path / "db.sqlite"
    jm, runtime, cell = _manager(db)
    lock = LockAfter(db)  # the database locks after the scan, before the first attempt
    jm.controller.scan = lock.after(jm.controller.scan)
    job = jm.submit("centre", None)
    _wait(jm)
    moves_after = len(_targeted(cell))
    assert moves_after == 1  # the scan's park, and nothing after the refused attempt record
    assert not runtime.motion_lock.locked()
    lock.release()
    _drained(jm)
    row = runtime.store.get_job(job)
    assert row.status == "failed" and "before it moves" in row.error
    assert runtime.store.list_attempts(AttemptFilter(job_id=job)) == []  # none was made
    jm.close()


def _attempts_published(runtime):
    seen = []
    runtime.events.listen(lambda kind, data: seen.append(data) if kind == "harvest.attempt" else 0)
    return seen


def test_locked_at_attempt_end_loses_no_attempt(tmp_path, short_busy):
    db = tmp_path / "db.sqlite"
    jm, runtime, _ = _manager(db)
    published = _attempts_published(runtime)
    lock = LockAfter(db)  # the first fruit's outcome meets a lock; the second cannot start
    jm.controller.phases.place = lock.after(jm.controller.phases.place)
    job = jm.submit("centre", None)
    _wait(jm)
    assert not runtime.motion_lock.locked()
    assert jm.writes.waiting == 2  # the first outcome, and the job's end behind it
    lock.release()
    _drained(jm)
    stored = runtime.store.list_attempts(AttemptFilter(job_id=job))
    assert len(stored) == len(published) == 1  # the second fruit was not tried unrecorded
    assert stored[0].detail["key"] == published[0]["key"] and stored[0].outcome == "picked"
    row = runtime.store.get_job(job)
    assert row.status == "failed" and "before it moves" in row.error
    jm.close()


def test_disk_full_at_attempt_end_loses_no_attempt(tmp_path, monkeypatch):
    with small_disk(tmp_path / "disk", 2, monkeypatch) as (disk, kind):
        if kind != "tmpfs":
            pytest.fail("this test needs a real small filesystem (mount -t tmpfs, as root)")
        jm, runtime, _ = _manager(disk / "db.sqlite")
        published = _attempts_published(runtime)
        filler = disk / "filler"
        place = jm.controller.phases.place

        def place_then_fill():  # the disk fills while the first fruit is placed
            place()
            if not filler.exists():
                with open(filler, "wb") as f, contextlib.suppress(OSError):
                    while True:
                        f.write(b"\0" * 65536)

        jm.controller.phases.place = place_then_fill
        job = jm.submit("centre", None)
        _wait(jm)
        assert not runtime.motion_lock.locked()
        assert jm.writes.waiting >= 1 and "full" in (jm.writes.last_error or "")
        filler.unlink()  # room again
        _drained(jm)
        stored = runtime.store.list_attempts(AttemptFilter(job_id=job))
        assert len(stored) == len(published) == 1 and stored[0].outcome == "picked"
        row = runtime.store.get_job(job)
        assert row.status == "failed" and "full" in row.error
        jm.close()
        runtime.store.close()


def test_a_broken_store_answers_503_with_the_cause(tmp_path):
    from tests.fixtures.service import offline_client

    with offline_client(tmp_path) as client:
        con = sqlite3.connect(tmp_path / "pickpoint.db")
        con.execute("DROP TABLE attempts")  # the database under the service is damaged
        con.close()
        r = client.get("/api/v1/harvests")
        assert r.status_code == 503 and "store is unavailable" in r.json()["detail"], r.text
        assert "attempts" in r.json()["detail"]  # and says what failed
