"""Which attempts are stored: SQLAlchemy's session events on the service's store.

:class:`StoredAttempts` watches every ORM session bound to one engine (the store's). A flush
that inserts an attempt with a final outcome, or changes a stored attempt's outcome to one
(``started`` is not final: it is what the harvest job stores before the first motion), is
noted; once that transaction has **committed**, ``on_stored(rows)`` gets the attempts' columns;
a rollback forgets them. So the MQTT link publishes only what the database holds, from
whatever writes it (``Store.record_attempt``, ``Store.finish_attempt`` through the harvest
job's write queue and its retries, ``Store.close_interrupted``), without a hook in the store.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from sqlalchemy import Engine, event, inspect, select
from sqlalchemy.orm import Session, UOWTransaction

from app.service.store.models import Attempt

log = logging.getLogger(__name__)

NOT_FINAL = frozenset({"started"})


class StoredAttempts:
    """See the module docstring; :meth:`close` stops watching."""

    def __init__(self, engine: Engine, on_stored: Callable[[list[dict[str, Any]]], None]):
        self.engine, self.on_stored = engine, on_stored
        self._key = f"pickpoint.mqtt.{id(self)}"
        self._listeners = (
            ("after_flush", self._flushed),
            ("after_commit", self._committed),
            ("after_rollback", self._rolled_back),
        )
        for name, fn in self._listeners:
            event.listen(Session, name, fn)

    def close(self) -> None:
        for name, fn in self._listeners:
            if event.contains(Session, name, fn):
                event.remove(Session, name, fn)

    def _ours(self, session: Session) -> bool:
        return session.bind is self.engine

    def _flushed(self, session: Session, _flush: UOWTransaction) -> None:
        if not self._ours(session):
            return
        for obj in (*session.new, *session.dirty):
            if not isinstance(obj, Attempt) or obj.outcome in NOT_FINAL:
                continue
            state = inspect(obj)
            if obj in session.dirty and not state.attrs.outcome.history.has_changes():
                continue  # its outcome was final already: published then
            session.info.setdefault(self._key, {})[obj.id] = columns(obj)

    def _committed(self, session: Session) -> None:
        rows = session.info.pop(self._key, None) if self._ours(session) else None
        if rows:
            self.on_stored([rows[k] for k in sorted(rows)])

    def _rolled_back(self, session: Session) -> None:
        session.info.pop(self._key, None)


def columns(attempt: Attempt) -> dict[str, Any]:
    """An attempt's columns, by name."""
    return {a.key: getattr(attempt, a.key) for a in inspect(attempt).mapper.column_attrs}


def final_attempts(engine: Engine, session_id: int) -> list[dict[str, Any]]:
    """The attempts of the store's session ``session_id`` with a final outcome, by id."""
    q = select(Attempt).where(Attempt.session_id == session_id, Attempt.outcome.not_in(NOT_FINAL))
    with Session(engine) as s:
        return [columns(a) for a in s.scalars(q.order_by(Attempt.id))]
