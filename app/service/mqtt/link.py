"""The cell's MQTT link (docs/mqtt.md): paho-mqtt to the farm's broker, fed by the outbox.

:func:`start_link` (from the runtime, when ``settings.mqtt_url`` is set) opens the outbox,
starts watching the store (:class:`~app.service.mqtt.capture.StoredAttempts`: every attempt
whose final outcome is committed is put in the outbox, fsynced, before anything is sent),
queues what the last run stored but did not queue (:meth:`MqttLink.recover`), connects and
starts the sender. The link's parts:

- paho's network thread connects, reconnects with a backoff (1 s doubling to
  ``RECONNECT_MAX_S``), and on each connection publishes the retained ``online`` status; the
  broker holds the retained ``offline`` last will for when the cell vanishes;
- the sender (:class:`~app.service.supervisor.Supervised` thread ``mqtt``, restarted when it
  fails) publishes the outbox's oldest message with QoS 1, one at a time so that the order
  holds, deletes it on PUBACK, and publishes telemetry (QoS 0) at ``mqtt_telemetry_hz``; every
  ``WATCH_S`` it starts paho's network thread again if that has ended;
- the event bus's events but telemetry go to ``events`` (QoS 0) while connected.

A message whose PUBACK is lost with its connection is sent again by paho on reconnecting
(flagged DUP); one not acknowledged within ``RESEND_AFTER_S`` while connected is published
again. Either way a consumer may see an attempt twice, with the same id, and must drop the
second (the broker's QoS 1 is at least once). :meth:`MqttLink.close` publishes the retained
``offline`` (a clean shutdown) and disconnects. The link reads every cell's retained status
(:mod:`app.service.mqtt.farm_status`, for the farm page); no command topic is subscribed
unless ``settings.mqtt_commands`` is on: then the stop (:mod:`app.service.mqtt.commands`).
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
import threading
import time
from typing import Any, Protocol
from urllib.parse import urlsplit

import paho.mqtt.client as paho

from app.service.events import EventBus
from app.service.mqtt import topics
from app.service.mqtt.capture import StoredAttempts, final_attempts
from app.service.mqtt.commands import Commands, Stoppable
from app.service.mqtt.farm_status import FarmStatus
from app.service.mqtt.outbox import Outbox
from app.service.settings import Settings
from app.service.store import Store
from app.service.supervisor import Supervised

log = logging.getLogger(__name__)

RECONNECT_MAX_S = 8
RESEND_AFTER_S = 30.0
WATCH_S = 1.0
IDLE_WAIT_S = 0.2


class Service(topics.Telemetry, Stoppable, Protocol):
    """What the link needs of the service (the runtime)."""

    settings: Settings
    store: Store | None
    events: EventBus
    session_id: int | None


class MqttLink:
    """See the module docstring."""

    def __init__(self, settings: Settings, service: Service, outbox: Outbox):
        self.settings, self.service, self.outbox = settings, service, outbox
        self.cell = settings.cell_id
        self.topics = topics.Topics(self.cell)
        self.url = urlsplit(settings.mqtt_url)
        self.port = self.url.port or (8883 if self.url.scheme == "mqtts" else 1883)
        self.client = self._client()
        self.connected = threading.Event()
        self.sent = 0  # attempts acknowledged by the broker, since start
        self.resent = 0  # attempts published again (no PUBACK in time)
        self.unqueued = 0  # attempts the outbox could not take (its disk failed): see problems
        self.last_error: str | None = None
        self.network_restarts = 0  # paho's network thread found ended and started again
        self.connected_since: float | None = None
        self._wake = threading.Event()
        self._period = 1.0 / settings.mqtt_telemetry_hz
        self.thread = Supervised("mqtt", self._send)
        self.stored = StoredAttempts(service.store.engine, self._queue)
        self.commands = (
            Commands(self.cell, service, service.events.publish) if settings.mqtt_commands else None
        )
        self.farm = FarmStatus()  # every cell's retained status, for the farm page

    def _client(self) -> paho.Client:
        s = self.settings
        client = paho.Client(
            paho.CallbackAPIVersion.VERSION2,
            client_id=f"pickpoint-{self.cell}",
            clean_session=True,
            protocol=paho.MQTTv311,
        )
        client.suppress_exceptions = True  # a failing callback is logged, never ends the loop
        if s.mqtt_username is not None:
            password = s.mqtt_password.get_secret_value() if s.mqtt_password else None
            client.username_pw_set(s.mqtt_username, password)
        if self.url.scheme == "mqtts":
            client.tls_set(ca_certs=str(s.mqtt_tls_ca) if s.mqtt_tls_ca else None)
        will = topics.status_message(self.cell, "offline", reason="lost")
        client.will_set(self.topics.status, will, qos=1, retain=True)
        client.reconnect_delay_set(1, RECONNECT_MAX_S)
        client.on_connect, client.on_disconnect = self._on_connect, self._on_disconnect
        client.on_connect_fail = self._on_connect_fail
        return client

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        self.recover()
        port = self.port
        # listening first: what the first connection brings (a retained stop refused) is an event
        self.service.events.listen(self._on_event)
        self.client.connect_async(self.url.hostname, port, self.settings.mqtt_keepalive_s)
        self.client.loop_start()
        self.thread.start()
        log.info("mqtt: cell %s publishing to %s:%d", self.cell, self.url.hostname, port)

    def recover(self) -> int:
        """Queue what the outbox's last store session stored with a final outcome but did not
        queue (the service died between the two commits; the outbox was full), after what is
        queued already; then serve this session. Returns how many were queued."""
        last, now = self.outbox.session, self.service.session_id
        missing = []
        if last is not None and last != now:
            queued = self.outbox.queued_attempts(last)
            missing = [
                a for a in final_attempts(self.service.store.engine, last) if a["id"] not in queued
            ]
        if missing:
            log.warning(
                "mqtt: %d attempt(s) of session %d were stored but not queued: queued now",
                len(missing),
                last,
            )
            self._queue(missing)
        if now is not None:
            self.outbox.serve(now)
        return len(missing)

    def close(self, timeout: float = 5.0) -> None:
        """A clean shutdown: stop queueing and sending, publish ``offline``, disconnect."""
        self.service.events.unlisten(self._on_event)
        self.stored.close()
        self.thread.stop(timeout)
        if self.connected.is_set():
            bye = topics.status_message(self.cell, "offline", reason="shutdown")
            info = self.client.publish(self.topics.status, bye, qos=1, retain=True)
            with contextlib.suppress(RuntimeError, ValueError):
                info.wait_for_publish(timeout)
        self.client.disconnect()
        self.client.loop_stop()
        if len(self.outbox):
            log.warning(
                "mqtt: %d attempt(s) wait in the outbox for the next start", len(self.outbox)
            )
        self.outbox.close()

    # ------------------------------------------------------------------ health

    def problems(self) -> list[str]:
        """What is wrong with the link now (``/health``)."""
        out = []
        box, n = self.outbox, len(self.outbox)
        if not self.connected.is_set():
            why = f" ({self.last_error})" if self.last_error else ""
            out.append(f"mqtt: not connected to the broker{why}; {n} attempt(s) wait on disk")
        if box.full:
            out.append(
                f"mqtt: the outbox is full ({n} of {box.max_messages}): new attempts are not "
                "queued for the broker (they are in the store)"
            )
        if box.refused:
            out.append(
                f"mqtt: {box.refused} attempt(s) refused by the full outbox: not published until "
                "the service starts again"
            )
        if self.unqueued:
            out.append(
                f"mqtt: {self.unqueued} attempt(s) could not be queued ({self.last_error}): not "
                "published until the service starts again"
            )
        problem = self.thread.problem()
        return [*out, problem] if problem else out

    def health(self) -> dict[str, Any]:
        """The link as ``/health`` shows it (attribute reads: no I/O, no lock)."""
        oldest = self.outbox.oldest_at
        return {
            "connected": self.connected.is_set(),
            "broker": f"{self.url.hostname}:{self.port}",
            "cell": self.cell,
            "queued": len(self.outbox),
            "oldest_queued_s": round(time.time() - oldest, 1) if oldest is not None else None,
            "outbox_max": self.outbox.max_messages,
            "sent": self.sent,
            "resent": self.resent,
            "network_restarts": self.network_restarts,
            "refused": self.outbox.refused_total,
            "last_error": self.last_error,
            "commands": "stop" if self.commands is not None else None,
        }

    # ------------------------------------------------------------------ the store's side

    def _queue(self, rows: list[dict[str, Any]]) -> None:
        """Put stored attempts in the outbox (the store's committing thread; never raises)."""
        for row in rows:
            key = topics.message_id(self.cell, row["id"])
            try:
                body = topics.attempt_body(self.cell, row)
                session = row.get("session_id")
                self.outbox.put(key, self.topics.attempts, body, session=session, attempt=row["id"])
            except Exception as e:
                self.unqueued += 1
                self.last_error = f"the outbox failed: {type(e).__name__}: {e}"
                log.exception("mqtt: attempt %s could not be queued (until the next start)", key)
        self._wake.set()

    # ------------------------------------------------------------------ paho's thread

    def _on_connect(self, client: paho.Client, _u: object, _f: object, rc: Any, _p: object) -> None:
        if rc.is_failure:  # bad credentials, not authorised: paho tries again, so do the logs
            self._note(f"the broker refused the connection: {rc}", logging.ERROR)
            return
        online = topics.status_message(self.cell, "online", harvest=self.service.harvest_state())
        client.publish(self.topics.status, online, qos=1, retain=True)
        self.farm.subscribe(client)
        if self.commands is not None:
            self.commands.subscribe(client)
        self.connected_since, self.last_error = time.time(), None
        self.connected.set()
        self._wake.set()
        log.info("mqtt: connected; %d attempt(s) to send", len(self.outbox))

    def _on_connect_fail(self, _c: paho.Client, _u: object) -> None:
        self._note(f"cannot reach the broker at {self.url.hostname}:{self.port} (retrying)")

    def _on_disconnect(self, _c: paho.Client, _u: object, _f: object, rc: Any, _p: object) -> None:
        was_up = self.connected.is_set()
        self.connected.clear()
        if rc.is_failure and was_up:  # (after a refusal, the refusal says why)
            self._note(f"connection lost: {rc} (reconnecting)")

    def _note(self, message: str, level: int = logging.WARNING) -> None:
        """The link's last error, logged when it changes (paho retries every few seconds)."""
        if message != self.last_error:
            log.log(level, "mqtt: %s", message)
        self.last_error = message

    def _on_event(self, kind: str, data: Any) -> None:
        if self.connected.is_set():
            try:
                body = topics.event_message(self.cell, kind, data)
            except (TypeError, ValueError) as e:  # e.g. a NaN: JSON has none
                log.warning("mqtt: event %s not published: %s", kind, e)
                return
            self.client.publish(self.topics.events, body, qos=0)

    # ------------------------------------------------------------------ the sender

    def _send(self, stop: threading.Event) -> None:
        inflight: tuple[int, paho.MQTTMessageInfo, float] | None = None
        next_telemetry = next_watch = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_watch:  # paho's network thread is not supervised: watch it here
                next_watch = now + WATCH_S
                if self.client.loop_start() == paho.MQTT_ERR_SUCCESS:  # it had ended: again
                    self.network_restarts += 1
                    log.error("mqtt: paho's network thread had ended; started again")
            up = self.connected.is_set()
            if up and now >= next_telemetry:
                body = topics.telemetry_message(self.cell, self.service, len(self.outbox))
                self.client.publish(self.topics.telemetry, body, qos=0)
                next_telemetry = now + self._period
            if inflight is not None:
                seq, info, at = inflight
                if _acked(info):
                    self.outbox.remove(seq)
                    self.sent += 1
                    inflight = None
                    continue
                if up and now - at > RESEND_AFTER_S:
                    log.warning("mqtt: no PUBACK for seq %d in %.0f s: sent again", seq, now - at)
                    self.resent += 1
                    inflight = None
                else:
                    with contextlib.suppress(RuntimeError, ValueError):
                        info.wait_for_publish(min(IDLE_WAIT_S, max(next_telemetry - now, 0.01)))
                    continue
            head = self.outbox.head() if up else None
            if head is None:
                self._wake.wait(min(IDLE_WAIT_S, max(next_telemetry - now, 0.01)))
                self._wake.clear()
                continue
            info = self.client.publish(head.topic, topics.attempt_message(head.seq, head.body), 1)
            if info.rc == paho.MQTT_ERR_SUCCESS:
                inflight = (head.seq, info, now)
            # else: the connection went meanwhile; sent again once it is back


def _acked(info: paho.MQTTMessageInfo) -> bool:
    try:
        return info.is_published()
    except (RuntimeError, ValueError):
        return False


class OutboxError(RuntimeError):
    """The outbox file cannot be opened (the service does not start without it)."""


def start_link(service: Service, stack: contextlib.ExitStack) -> MqttLink | None:
    """The link when ``settings.mqtt_url`` is set (closed by ``stack``), else None."""
    s = service.settings
    if s.mqtt_url is None:
        return None
    try:
        outbox = Outbox(s.mqtt_outbox, s.mqtt_outbox_max)
    except (OSError, sqlite3.Error) as e:
        raise OutboxError(f"PICKPOINT_MQTT_OUTBOX {s.mqtt_outbox}: cannot open it: {e}") from e
    stack.callback(outbox.close)  # if the link cannot be built; closing twice is harmless
    link = MqttLink(s, service, outbox)
    link.start()
    stack.callback(link.close)
    return link
