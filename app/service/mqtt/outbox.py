"""The MQTT outbox: attempts wait here, on disk, until the broker has acknowledged them.

A SQLite file (``settings.mqtt_outbox``) in WAL mode with ``synchronous=FULL``: :meth:`Outbox.put`
returns once its row is committed and fsynced, so a queued attempt survives a crash of the
service or of the machine. The sender reads the oldest row (:meth:`Outbox.head`), publishes it,
and deletes it (:meth:`Outbox.remove`) only on the broker's PUBACK. A crash between the PUBACK
and the delete sends that message again after the restart, with the same idempotent id: a
consumer drops what it has already seen (docs/mqtt.md).

Rows are numbered by ``AUTOINCREMENT``: the number is the message's ``seq``, increasing in the
order the attempts were queued and never reused, also across restarts (until the file is
deleted). The outbox holds at most ``max_messages``; a :meth:`Outbox.put` beyond it refuses
the message (returns None), logs an error and counts it (``refused``, also kept in the file),
and ``/health`` says so: nothing is dropped silently (the attempt itself is in the store).

The file also keeps which attempts of the service's store session were queued (``queued``,
written in the same transaction as the message) and that session (:attr:`Outbox.session`),
so that the next start can queue what the last one stored but did not queue (a crash between
the store's commit and the outbox's, an outbox refused for being full):
:meth:`app.service.mqtt.link.MqttLink.recover`.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

SCHEMA = """
CREATE TABLE IF NOT EXISTS messages (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    key TEXT NOT NULL,
    topic TEXT NOT NULL,
    body BLOB NOT NULL,
    queued_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS queued (
    session INTEGER NOT NULL,
    attempt INTEGER NOT NULL,
    PRIMARY KEY (session, attempt)
);
"""


@dataclass(frozen=True)
class Queued:
    """One message waiting: its ``seq``, idempotent ``key``, ``topic`` and stored ``body``."""

    seq: int
    key: str
    topic: str
    body: bytes
    queued_at: float


class Outbox:
    """See the module docstring. Thread-safe; ``close()`` when done."""

    def __init__(self, path: Path, max_messages: int):
        self.path, self.max_messages = Path(path), max_messages
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._lock = threading.Lock()
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")  # fsync at every commit
            self._db.executescript(SCHEMA)
            self._count = self._db.execute("SELECT count(*) FROM messages").fetchone()[0]
            self.oldest_at = self._oldest()  # unix s, None when empty (read without the file)
        self.refused_total = self._counter("refused") or 0  # ever, in this file
        self.session = self._counter("session")  # the store session it last served
        self.refused = 0  # since this process opened it
        if self._count:
            log.info("mqtt outbox %s: %d message(s) from before wait to be sent", path, self._count)

    def __len__(self) -> int:
        return self._count

    @property
    def full(self) -> bool:
        return self._count >= self.max_messages

    def _counter(self, name: str) -> int | None:
        row = self._db.execute("SELECT value FROM counters WHERE name = ?", (name,)).fetchone()
        return row[0] if row else None

    def serve(self, session: int) -> None:
        """From now on the outbox serves the store's ``session``; the ledger of what was queued
        is cleared (the last session's recovery is done)."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                self._db.execute("DELETE FROM queued")
                self._db.execute(
                    "INSERT INTO counters VALUES ('session', ?) "
                    "ON CONFLICT(name) DO UPDATE SET value = excluded.value",
                    (session,),
                )
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self.session = session

    def queued_attempts(self, session: int) -> set[int]:
        """The attempts of the store's ``session`` that were queued (sent or not)."""
        with self._lock:
            rows = self._db.execute("SELECT attempt FROM queued WHERE session = ?", (session,))
            return {r[0] for r in rows}

    def put(
        self,
        key: str,
        topic: str,
        body: bytes,
        *,
        session: int | None = None,
        attempt: int | None = None,
    ) -> int | None:
        """Queue a message durably; its ``seq``, or None when the outbox is full (refused).
        With ``session`` and ``attempt`` (the attempt's store session and id), the ledger notes
        it in the same transaction."""
        with self._lock:
            if self._count >= self.max_messages:
                self.refused += 1
                self.refused_total += 1
                self._db.execute(
                    "INSERT INTO counters VALUES ('refused', 1) "
                    "ON CONFLICT(name) DO UPDATE SET value = value + 1"
                )
                log.error(
                    "mqtt outbox full (%d messages): %s is not queued and will not be "
                    "published (it is in the store; %d refused so far)",
                    self._count,
                    key,
                    self.refused,
                )
                return None
            self._db.execute("BEGIN IMMEDIATE")
            try:
                cur = self._db.execute(
                    "INSERT INTO messages (key, topic, body, queued_at) VALUES (?, ?, ?, ?)",
                    (key, topic, body, now := time.time()),
                )
                if session is not None and attempt is not None:
                    self._db.execute(
                        "INSERT OR IGNORE INTO queued VALUES (?, ?)", (session, attempt)
                    )
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._count += 1
            if self.oldest_at is None:
                self.oldest_at = now
            return cur.lastrowid

    def head(self) -> Queued | None:
        """The oldest message waiting, or None."""
        with self._lock:
            row = self._db.execute(
                "SELECT seq, key, topic, body, queued_at FROM messages ORDER BY seq LIMIT 1"
            ).fetchone()
        return Queued(*row) if row is not None else None

    def remove(self, seq: int) -> None:
        """Forget a message the broker has acknowledged."""
        with self._lock:
            cur = self._db.execute("DELETE FROM messages WHERE seq = ?", (seq,))
            self._count -= cur.rowcount
            self.oldest_at = self._oldest()

    def _oldest(self) -> float | None:
        row = self._db.execute("SELECT min(queued_at) FROM messages").fetchone()
        return row[0]

    def close(self) -> None:
        with self._lock:
            self._db.close()
