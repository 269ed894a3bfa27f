"""The MQTT link against a real Mosquitto broker (tests/fixtures/mosquitto.py): every attempt the
service stores arrives exactly once, in order, with its idempotent id and sequence number; a
broker down for 30 s loses none; a restart with a full outbox sends the rest; a full outbox
degrades ``/health``; the status topic says online and offline.

The service runs as it does in production (``create_app`` with its lifespan, ``RIG=none``), and
its attempts are written through its own store, as the harvest job writes them: recorded
``started`` (not published: not final), then finished with the outcome (published once
committed)."""

from __future__ import annotations

import datetime as dt
import time

import pytest
from sqlalchemy.orm import Session

from app.service.mqtt.outbox import Outbox
from app.service.settings import Settings, host_cell_id
from app.service.store.models import Attempt
from tests.fixtures.mosquitto import Listener, running_broker
from tests.fixtures.service import offline_client

CELL = "cell-t"


def store_attempts(runtime, n: int, outcome: str = "picked") -> list[int]:
    """``n`` attempts through the service's store, as a harvest job stores them."""
    ids = []
    for i in range(n):
        row = runtime.store.record_attempt(
            method="analytical", outcome="started", session_id=runtime.session_id
        )
        runtime.store.finish_attempt(
            row.id,
            outcome=outcome,
            g=[0.5, 0.01 * i, 0.5],
            finished_at=dt.datetime.now(dt.UTC),
            detail={"why": "test"},
        )
        ids.append(row.id)
    return ids


def health(client) -> dict:
    r = client.get("/api/v1/health")
    assert r.status_code == 200, r.text
    return r.json()


def service(tmp_path, broker_url: str, **overrides):
    values = {"mqtt_url": broker_url, "cell_id": CELL, "mqtt_outbox": tmp_path / "outbox.db"}
    return offline_client(tmp_path, **(values | overrides))


def first_arrivals(messages: list[dict]) -> list[str]:
    seen, out = set(), []
    for m in messages:
        if m["id"] not in seen:
            seen.add(m["id"])
            out.append(m["id"])
    return out


def test_every_stored_attempt_arrives_exactly_once_with_its_id_and_sequence(tmp_path, mosquitto):
    heard = Listener(mosquitto, f"pickpoint/{CELL}/#")
    try:
        with service(tmp_path, mosquitto.url, mqtt_telemetry_hz=2.0) as client:
            runtime = client.app.state.runtime
            heard.wait("the retained online status", lambda: heard.on("status"))
            ids = store_attempts(runtime, 25)
            missed = runtime.store.record_attempt(method="lr", outcome="missed")  # final at once
            ids.append(missed.id)
            expected = [f"{CELL}:{i}" for i in ids]
            got = heard.wait("26 attempts", lambda: len(heard.on("attempts")) >= 26 or None)
            time.sleep(1.0)  # a duplicate would come now
            got = heard.on("attempts")
            assert [m["id"] for m in got] == expected  # each once, in the order stored
            seqs = [m["seq"] for m in got]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
            first = got[0]
            assert first["cell"] == CELL and first["schema"] == 1
            assert first["attempt"]["outcome"] == "picked"
            assert first["attempt"]["g_y"] == 0.0 and first["attempt"]["detail"] == {"why": "test"}
            assert first["attempt"]["finished_at"].endswith("+00:00")
            assert got[-1]["attempt"]["method"] == "lr"
            assert not any(m["attempt"]["outcome"] == "started" for m in got)
            telemetry = heard.wait("telemetry", lambda: heard.on("telemetry"))
            assert telemetry[-1]["harvest"] == "idle" and telemetry[-1]["health"] == "ok"
            h = health(client)
            assert h["status"] == "ok", h
            assert h["mqtt"]["connected"] and h["mqtt"]["sent"] == 26 and h["mqtt"]["queued"] == 0
        status = heard.wait(
            "offline on shutdown", lambda: heard.on("status")[-1]["state"] == "offline"
        )
        assert heard.on("status")[0]["state"] == "online" and status
        assert heard.on("status")[-1]["reason"] == "shutdown"
    finally:
        heard.close()


def test_the_network_thread_ended_is_started_again_and_sends(tmp_path, mosquitto):
    heard = Listener(mosquitto, f"pickpoint/{CELL}/attempts")
    try:
        with service(tmp_path, mosquitto.url) as client:
            link = client.app.state.runtime.mqtt
            heard.wait("connected", lambda: link.connected.is_set())
            link.client.loop_stop()  # as if paho's thread had died
            (kept,) = store_attempts(client.app.state.runtime, 1)
            heard.wait("the attempt", lambda: heard.on("attempts"), 10)
            assert heard.on("attempts")[0]["id"] == f"{CELL}:{kept}"
            done = heard.wait(  # its PUBACK needs the network thread: the sender restarts it
                "the PUBACK", lambda: health(client)["mqtt"]["queued"] == 0 or None, 10
            )
            assert done and health(client)["mqtt"]["network_restarts"] == 1
    finally:
        heard.close()


def test_a_rolled_back_attempt_is_not_published(tmp_path, mosquitto):
    heard = Listener(mosquitto, f"pickpoint/{CELL}/attempts")
    try:
        with service(tmp_path, mosquitto.url) as client:
            runtime = client.app.state.runtime
            with Session(runtime.store.engine) as s:
                s.add(Attempt(cell=runtime.store.cell, method="analytical", outcome="picked"))
                s.flush()  # the row exists in the transaction, which then rolls back
                s.rollback()
            (kept,) = store_attempts(runtime, 1)
            heard.wait("the kept attempt", lambda: heard.on("attempts"))
            time.sleep(0.5)
            assert [m["id"] for m in heard.on("attempts")] == [f"{CELL}:{kept}"]
    finally:
        heard.close()


@pytest.mark.slow  # CI runs it in `make test-slow`: the default suite must stay well under 15 min
def test_a_broker_down_for_30_s_loses_no_attempt_and_keeps_their_order(tmp_path):
    """The broker is stopped (SIGTERM, as ``systemctl stop``) for 30 s while attempts are
    stored, then started again. The farm's subscriber keeps a persistent session
    (``clean_session=False``, QoS 1), and the broker persists it to its folder, as a farm's
    broker does: without that, what the broker delivers in the first second after its restart
    would depend on which client reconnects first, not on the cell."""
    with running_broker(tmp_path / "mosquitto", persistence=True) as broker:
        broker_down_for_30_s(tmp_path, broker)


def broker_down_for_30_s(tmp_path, broker) -> None:
    heard = Listener(broker, f"pickpoint/{CELL}/attempts", persistent=True)
    try:
        with service(tmp_path, broker.url) as client:
            runtime = client.app.state.runtime
            before = store_attempts(runtime, 5)
            heard.wait("the first 5", lambda: len(heard.on("attempts")) >= 5 or None)
            broker.stop(graceful=True)
            down_at, during = time.monotonic(), []
            while time.monotonic() - down_at < 30.0:
                during += store_attempts(runtime, 2)
                time.sleep(2.0)
            h = health(client)
            assert h["status"] == "degraded", h
            assert any("not connected to the broker" in p for p in h["problems"]), h
            assert h["mqtt"]["queued"] == len(during) and not h["mqtt"]["connected"]
            broker.start()
            after = store_attempts(runtime, 3)
            everything = [f"{CELL}:{i}" for i in before + during + after]
            heard.wait(
                "every attempt after the restart",
                lambda: set(everything) <= {m["id"] for m in heard.on("attempts")},
                timeout=60,
            )
            got = heard.on("attempts")
            assert first_arrivals(got) == everything  # none lost, in the order stored
            assert len(during) >= 28, len(during)
            heard.wait("a healthy link", lambda: health(client)["status"] == "ok")
    finally:
        heard.close()


def test_a_restart_with_attempts_in_the_outbox_sends_them(tmp_path, mosquitto):
    mosquitto.stop()  # the first run never reaches the broker
    with service(tmp_path, mosquitto.url) as client:
        first = store_attempts(client.app.state.runtime, 7)
        h = health(client)
        assert h["status"] == "degraded" and h["mqtt"]["queued"] == 7, h
    assert len(Outbox(tmp_path / "outbox.db", 100)) == 7  # on disk after the shutdown
    mosquitto.start()
    heard = Listener(mosquitto, f"pickpoint/{CELL}/attempts")
    try:
        time.sleep(0.3)  # subscribed before the service connects
        with service(tmp_path, mosquitto.url) as client:
            second = store_attempts(client.app.state.runtime, 3)
            expected = [f"{CELL}:{i}" for i in first + second]
            heard.wait("all 10", lambda: len(heard.on("attempts")) >= 10 or None)
            time.sleep(0.5)
            got = heard.on("attempts")
            assert [m["id"] for m in got] == expected
            assert [m["seq"] for m in got] == sorted(m["seq"] for m in got)
            assert health(client)["mqtt"]["queued"] == 0
    finally:
        heard.close()


def test_a_full_outbox_degrades_health_and_refuses_no_attempt_silently(tmp_path, mosquitto):
    mosquitto.stop()
    with service(tmp_path, mosquitto.url, mqtt_outbox_max=10) as client:
        store_attempts(client.app.state.runtime, 12)
        h = health(client)
        assert h["mqtt"]["queued"] == 10 and h["mqtt"]["refused"] == 2, h
        assert any("the outbox is full (10 of 10)" in p for p in h["problems"]), h
        assert any("2 attempt(s) refused" in p for p in h["problems"]), h
        mosquitto.start()
        heard = Listener(mosquitto, f"pickpoint/{CELL}/attempts")
        try:
            heard.wait("the 10 queued", lambda: len(heard.on("attempts")) >= 10 or None, 30)
            h = health(client)
            assert h["mqtt"]["queued"] == 0 and h["status"] == "degraded", h
            assert not any("is full" in p for p in h["problems"]), h
        finally:
            heard.close()
    assert Outbox(tmp_path / "outbox.db", 10).refused_total == 2  # kept with the outbox


def test_the_next_start_queues_what_was_stored_but_not_queued(tmp_path, mosquitto, monkeypatch):
    """What the outbox refused (full), and what it failed to take (as a crash between the
    store's commit and the outbox's would leave it), is queued when the service starts again."""
    mosquitto.stop()
    with service(tmp_path, mosquitto.url, mqtt_outbox_max=10) as client:
        runtime = client.app.state.runtime
        first = store_attempts(runtime, 5)
        put = Outbox.put

        def fails(self, *a, **kw):
            raise OSError("disk I/O error")

        monkeypatch.setattr(Outbox, "put", fails)
        lost = store_attempts(runtime, 1)
        monkeypatch.setattr(Outbox, "put", put)
        rest = store_attempts(runtime, 7)  # 5 fit, 2 are refused
        h = health(client)
        assert h["mqtt"]["queued"] == 10 and h["mqtt"]["refused"] == 2, h
        assert any("could not be queued" in p for p in h["problems"]), h
    mosquitto.start()
    heard = Listener(mosquitto, f"pickpoint/{CELL}/attempts")
    try:
        time.sleep(0.3)
        with service(tmp_path, mosquitto.url) as client:
            everything = [f"{CELL}:{i}" for i in first + lost + rest]
            heard.wait("all 13", lambda: len(heard.on("attempts")) >= 13 or None)
            time.sleep(0.5)
            got = [m["id"] for m in heard.on("attempts")]
            assert sorted(got) == sorted(everything)  # each once
            assert got[:10] == [i for i in everything if i not in (everything[5], *everything[-2:])]
            assert health(client)["mqtt"]["queued"] == 0
    finally:
        heard.close()


def test_the_broker_refuses_a_cell_without_its_password(tmp_path, mosquitto):
    mosquitto.stop()
    mosquitto.require_password("cell-t", "a-long-broker-password")
    mosquitto.start()
    login = {"user": "cell-t", "password": "a-long-broker-password"}
    heard = Listener(mosquitto, f"pickpoint/{CELL}/status", **login)
    try:
        with service(tmp_path / "a", mosquitto.url, mqtt_username="cell-t") as client:
            time.sleep(1.0)
            h = health(client)
            assert not h["mqtt"]["connected"] and "refused" in h["mqtt"]["last_error"], h
        assert not heard.on("status")
        with service(
            tmp_path / "b", mosquitto.url, mqtt_username="cell-t", mqtt_password=login["password"]
        ) as client:
            heard.wait("online", lambda: heard.on("status"))
            assert health(client)["mqtt"]["connected"]
    finally:
        heard.close()


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("mqtt_url", "http://broker", "mqtt://host[:port]"),
        ("mqtt_url", "mqtt://user:pw@broker", "holds credentials"),
        ("mqtt_url", "mqtt://broker:70000", "Port out of range"),
        ("cell_id", "farm/cell", "not a short slug"),
        ("mqtt_telemetry_hz", 5.0, "less than or equal to 2"),
    ],
)
def test_bad_mqtt_settings_are_refused_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=field) as e:
        Settings(_env_file=None, **{field: value})
    assert message in str(e.value)


def test_any_host_name_gives_a_usable_default_cell_id():
    assert host_cell_id("orchard-3.farm.example") == "orchard-3-farm-example"  # a slug
    assert host_cell_id("a/b+c#d") == "a-b-c-d" and host_cell_id("") == "cell"
    assert len(host_cell_id("x" * 300)) == 64
    Settings(_env_file=None, cell_id=host_cell_id("x" * 300 + "/#"))  # accepted


def test_the_password_is_not_among_the_settings_a_person_sees():
    s = Settings(_env_file=None, mqtt_url="mqtt://broker", mqtt_password="secret-secret")
    assert "mqtt_password" not in s.describe() and "secret-secret" not in repr(s)
