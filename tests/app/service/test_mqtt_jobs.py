"""Harvest jobs' attempts on MQTT: the real JobManager and controller on in-memory franky
stand-ins (tests/fixtures/fake_franky.py) write to a SQLite store that an :class:`MqttLink`
watches, beside a real Mosquitto broker. Each attempt is published once with its final outcome
(never its ``started`` row), and an outcome the database refuses for a while (locked by another
connection) is published only once the job's write queue has stored it."""

from __future__ import annotations

import contextlib
import sqlite3
import threading
import time
from types import SimpleNamespace

from app.harvest.config import HarvestConfig
from app.service.events import EventBus
from app.service.harvest_jobs import JobManager
from app.service.mqtt.link import MqttLink
from app.service.mqtt.outbox import Outbox
from app.service.settings import Settings
from app.service.store import AttemptFilter, Store
from tests.fixtures.fake_franky import CentreMethods, fake_cell, scripted_controller
from tests.fixtures.mosquitto import Listener

CELL = "cell-j"


@contextlib.contextmanager
def harvesting(tmp_path, broker):
    """A job manager on a fake cell, its store watched by a started MQTT link."""
    store = Store.open(f"sqlite:///{tmp_path}/db.sqlite")
    settings = Settings(_env_file=None, mqtt_url=broker.url, cell_id=CELL)
    service = SimpleNamespace(
        settings=settings,
        store=store,
        events=EventBus(),
        telemetry=None,
        perception=None,
        harvest_state=lambda: "idle",
        problems=list,
        session_id=store.start_session(version="test", rig="none"),
    )
    link = MqttLink(settings, service, Outbox(tmp_path / "outbox.db", 1000))
    link.start()
    cell = fake_cell()
    jm = JobManager(
        cell=cell,
        methods=CentreMethods(),
        store=store,
        events=service.events,
        motion_lock=threading.Lock(),
        session_id=service.session_id,
        layout=scripted_controller(cell, None).layout,
        detector=None,
        config=HarvestConfig(radius=0.035),
        latest=lambda: None,
    )
    jm.controller = scripted_controller(cell, jm._on_event)
    try:
        yield jm, store
    finally:
        jm.close()
        link.close()
        store.close()


def _wait_job(jm, timeout=20):
    end = time.monotonic() + timeout
    while jm.running:
        assert time.monotonic() < end, "the job did not end"
        time.sleep(0.01)


def test_each_attempt_of_a_job_is_published_once_with_its_final_outcome(tmp_path, mosquitto):
    heard = Listener(mosquitto, f"pickpoint/{CELL}/attempts")
    try:
        with harvesting(tmp_path, mosquitto) as (jm, store):
            time.sleep(0.3)
            jobs = []
            for _ in range(3):
                jobs.append(jm.submit("centre", None))
                _wait_job(jm)
            stored = [a for j in jobs for a in store.list_attempts(AttemptFilter(job_id=j))]
            assert len(stored) == 6  # two fruit per job
            heard.wait("6 attempts", lambda: len(heard.on("attempts")) >= 6 or None)
            time.sleep(0.5)
            got = heard.on("attempts")
            assert [m["id"] for m in got] == [f"{CELL}:{a.id}" for a in stored]
            assert {m["attempt"]["outcome"] for m in got} == {"picked"}
            assert [m["attempt"]["detail"]["key"] for m in got] == [a.detail["key"] for a in stored]
            assert all(m["attempt"]["job_id"] in jobs for m in got)
    finally:
        heard.close()


def test_an_outcome_the_database_refuses_is_published_once_it_is_stored(
    tmp_path, mosquitto, monkeypatch
):
    monkeypatch.setattr("app.service.store.db.SQLITE_BUSY_TIMEOUT_MS", 100)
    heard = Listener(mosquitto, f"pickpoint/{CELL}/attempts")
    try:
        with harvesting(tmp_path, mosquitto) as (jm, store):
            place, lock, held = jm.controller.phases.place, contextlib.ExitStack(), []

            def place_then_lock():  # the first fruit's outcome meets a locked database
                place()
                if not held:
                    con = sqlite3.connect(
                        tmp_path / "db.sqlite",
                        timeout=0.1,
                        isolation_level=None,
                        check_same_thread=False,  # released from the test's thread
                    )
                    con.execute("BEGIN EXCLUSIVE")
                    lock.callback(con.close)
                    lock.callback(con.execute, "ROLLBACK")
                    held.append(con)

            jm.controller.phases.place = place_then_lock
            job = jm.submit("centre", None)
            _wait_job(jm, 60)
            assert jm.writes.waiting >= 1  # the outcome waits for the database
            time.sleep(1.0)
            assert heard.on("attempts") == []  # nothing that is not stored
            lock.close()  # the database is back: the write queue stores it
            heard.wait("the stored outcome", lambda: heard.on("attempts"), 20)
            time.sleep(0.5)
            (stored,) = store.list_attempts(AttemptFilter(job_id=job))
            (m,) = heard.on("attempts")
            assert m["id"] == f"{CELL}:{stored.id}" and m["attempt"]["outcome"] == "picked"
    finally:
        heard.close()
