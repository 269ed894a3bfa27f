"""The farm in the store: each cell's heartbeat row, and the farm-wide reads (cells, counts).

A cell's service writes its row in ``cells`` at start and every :data:`BEAT_EVERY_S`
(:class:`Heartbeat`): its dashboard's URL, version, rig, harvest state and ``last_seen``. A cell
not seen for :data:`OFFLINE_AFTER_S` is offline. The reads take every cell that has a heartbeat
row or attempts, so a cell's history stays visible after it is gone.

"Failed" is an attempt that ended without the fruit in the bin: every outcome but ``picked``,
``started`` (under way) and ``deferred`` (picked after the others).
"""

from __future__ import annotations

import datetime as dt
import logging
import statistics
import threading
from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy import func, select, union
from sqlalchemy.dialects import postgresql, sqlite

from app import __version__
from app.service.settings import Settings
from app.service.store.models import Attempt, CellRecord, Job, utcnow
from app.service.store.repository import Store
from app.service.store.writes import RETRYABLE, first_line

log = logging.getLogger(__name__)

BEAT_EVERY_S = 5.0
OFFLINE_AFTER_S = 3 * BEAT_EVERY_S
NOT_FAILED = ("picked", "started", "deferred")


@dataclass(frozen=True)
class CellInfo:
    """What the farm page shows of one cell (times UTC; ``median_cycle_s``: the median
    duration of today's finished attempts, s)."""

    cell: str
    url: str | None
    version: str | None
    rig: str | None
    state: str
    online: bool
    last_seen: dt.datetime | None
    picked_today: int
    failed_today: int
    success_rate: float | None  # picked / (picked + failed) today; None before any
    median_cycle_s: float | None
    last_attempt_at: dt.datetime | None
    last_outcome: str | None


def beat(
    store: Store,
    *,
    state: str,
    version: str,
    rig: str,
    url: str | None,
    session_id: int | None,
    started_at: dt.datetime,
) -> None:
    """Insert or update this cell's heartbeat row (one statement: two cells, or a cell and
    its restart, never race on it)."""
    values = {
        "id": store.cell,
        "url": url,
        "version": version,
        "rig": rig,
        "state": state,
        "session_id": session_id,
        "started_at": started_at,
        "last_seen": utcnow(),
    }
    dialect = postgresql if store.engine.dialect.name == "postgresql" else sqlite
    stmt = dialect.insert(CellRecord).values(**values)
    stmt = stmt.on_conflict_do_update(
        index_elements=[CellRecord.id], set_={k: v for k, v in values.items() if k != "id"}
    )
    with store.session() as s, s.begin():
        s.execute(stmt)


class Heartbeat:
    """Beats every ``every`` s on a thread of its own (a context manager: the runtime's stack
    starts and stops it); ``stop()`` writes ``stopped``. A store
    that refuses a beat is logged (once per new error) and tried again at the next."""

    def __init__(
        self,
        store: Store,
        state: Callable[[], str],
        settings: Settings,
        session: int | None,
        *,
        every: float = BEAT_EVERY_S,
    ):
        self.store, self.state, self.every = store, state, every
        self._fields = {
            "version": __version__,
            "rig": settings.rig,
            "url": settings.cell_url,
            "session_id": session,
        }
        self._started_at = utcnow()
        self._stop = threading.Event()
        self._last_error: str | None = None
        self.beats = 0
        self._thread = threading.Thread(target=self._run, name="heartbeat", daemon=True)

    def start(self) -> Heartbeat:
        self._beat(self.state())  # the cell is in the store before the service answers
        self._thread.start()
        return self

    def _beat(self, state: str) -> None:
        try:
            beat(self.store, state=state, started_at=self._started_at, **self._fields)
        except RETRYABLE as e:
            message = first_line(e)
            if message != self._last_error:
                log.warning("heartbeat: the store refused it: %s", message)
            self._last_error = message
            return
        self._last_error = None
        self.beats += 1

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            try:
                state = self.state()
            except Exception:
                log.exception("heartbeat: the cell's state could not be read")
                state = "unknown"
            self._beat(state)

    def __enter__(self) -> Heartbeat:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(self.every + 5.0)
        self._beat("stopped")


def known_cells(store: Store) -> list[str]:
    """Every cell with a heartbeat row, attempts or jobs, sorted."""
    q = union(select(CellRecord.id), select(Attempt.cell), select(Job.cell))
    with store.session() as s:
        return sorted(s.scalars(q))


def is_known(store: Store, cell: str) -> bool:
    """Whether ``cell`` has a heartbeat row, attempts or jobs (indexed lookups, not a scan)."""
    with store.session() as s:
        if s.get(CellRecord, cell) is not None:
            return True
        return any(
            s.scalar(select(model.id).where(model.cell == cell).limit(1)) is not None
            for model in (Attempt, Job)
        )


def counts(
    store: Store,
    *,
    cell: str | None = None,
    since: dt.datetime | None = None,
    until: dt.datetime | None = None,
) -> list[tuple[str, str, str, int]]:
    """Attempts as ``(cell, method, outcome, n)``, sorted, started in ``[since, until)``."""
    q = select(Attempt.cell, Attempt.method, Attempt.outcome, func.count())
    if cell is not None:
        q = q.where(Attempt.cell == cell)
    if since is not None:
        q = q.where(Attempt.started_at >= since)
    if until is not None:
        q = q.where(Attempt.started_at < until)
    q = q.group_by(Attempt.cell, Attempt.method, Attempt.outcome)
    with store.session() as s:
        return sorted((c, m, o, int(n)) for c, m, o, n in s.execute(q))


def job_counts(store: Store, *, cell: str | None = None) -> dict[str, int]:
    """Jobs by status (of ``cell``, or every cell's)."""
    q = select(Job.status, func.count()).group_by(Job.status)
    if cell is not None:
        q = q.where(Job.cell == cell)
    with store.session() as s:
        return {status: int(n) for status, n in s.execute(q)}


def farm_cells(
    store: Store, *, day_start: dt.datetime, now: dt.datetime | None = None
) -> list[CellInfo]:
    """:class:`CellInfo` of every known cell, by id; "today" is from ``day_start`` (aware)."""
    now, names = now or utcnow(), known_cells(store)
    with store.session() as s:
        beats = {r.id: r for r in s.scalars(select(CellRecord))}
        today = s.execute(
            select(Attempt.cell, Attempt.outcome, Attempt.duration_s).where(
                Attempt.started_at >= day_start
            )
        ).all()
        last_by = {}
        for cell in names:  # a farm has tens of cells: one short query each
            q = select(Attempt.started_at, Attempt.outcome).where(Attempt.cell == cell)
            q = q.order_by(Attempt.started_at.desc(), Attempt.id.desc()).limit(1)
            last_by[cell] = s.execute(q).first() or (None, None)
    out = []
    for cell in names:
        rows = [r for r in today if r.cell == cell]
        picked = sum(r.outcome == "picked" for r in rows)
        failed = sum(r.outcome not in NOT_FAILED for r in rows)
        durations = [r.duration_s for r in rows if r.duration_s is not None]
        b = beats.get(cell)
        seen = b.last_seen if b is not None else None
        online = seen is not None and b.state != "stopped"
        online = online and (now - seen).total_seconds() <= OFFLINE_AFTER_S
        t_last, o_last = last_by.get(cell, (None, None))
        out.append(
            CellInfo(
                cell=cell,
                url=b.url if b else None,
                version=b.version if b else None,
                rig=b.rig if b else None,
                state=(b.state if online else "offline") if b else "unknown",
                online=online,
                last_seen=seen,
                picked_today=picked,
                failed_today=failed,
                success_rate=picked / (picked + failed) if picked + failed else None,
                median_cycle_s=statistics.median(durations) if durations else None,
                last_attempt_at=t_last,
                last_outcome=o_last,
            )
        )
    return out
