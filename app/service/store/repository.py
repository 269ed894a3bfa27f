"""The store's API: what the service and the harvest controller record and read.

Each call is one short transaction; rows come back detached (plain attribute access, no lazy
loading), so they can cross threads. Thread-safe: every call opens its own session.

A store belongs to one cell (:attr:`Store.cell`): every row it writes carries it, and what it
cleans up at start (:meth:`Store.close_interrupted`) is its own. Reads see the whole farm unless
given a ``cell``. Many cells write to one PostgreSQL database at once: ids come from the
server's sequences, and an attempt's ``key`` makes its write idempotent (a retry after a lost
answer finds the row instead of adding one).
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import Engine, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.service.settings import default_cell_id
from app.service.store.db import make_engine, migrate
from app.service.store.learning import LearningRecords
from app.service.store.models import (
    Attempt,
    Base,
    CalibrationRecord,
    Job,
    ServiceSession,
    utcnow,
)
from app.service.store.values import aware, aware_db, set_points, vec3

log = logging.getLogger(__name__)

RowT = TypeVar("RowT", bound=Base)  # a row of one of the store's tables

JOB_STATUSES = ("queued", "running", "done", "failed", "cancelled")
# SQLite's INTEGER holds 64-bit signed integers; a Python int beyond them cannot even be bound
# (OverflowError), and no row can have such an id. PostgreSQL's INTEGER (the ids' type there)
# holds 32 bits: a larger id is refused by the server, so it is looked up as "no such row".
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
INT32_MAX = 2**31 - 1


class NotFound(LookupError):
    """No row with that id."""


@dataclass(frozen=True)
class AttemptFilter:
    """Which attempts :meth:`Store.list_attempts` returns (all given conditions hold)."""

    method: str | None = None
    outcome: str | None = None
    job_id: int | None = None
    cell: str | None = None  # None: every cell's
    since: dt.datetime | None = None  # started at or after (aware)
    until: dt.datetime | None = None  # started before (aware)
    limit: int = 1000
    offset: int = 0


class Store(LearningRecords):
    """The service's database (see models.py for the tables), written as cell ``cell``
    (default: the settings' default, the host name)."""

    def __init__(self, engine: Engine, *, cell: str | None = None):
        self.engine = engine
        self.cell = cell if cell is not None else default_cell_id()
        self._session = sessionmaker(engine, expire_on_commit=False)
        self._id_max = INT64_MAX if engine.dialect.name == "sqlite" else INT32_MAX

    @classmethod
    def open(cls, url: str, *, cell: str | None = None) -> Store:
        """Connect to ``url`` and apply the migrations (as ``cell``: see migrate)."""
        engine = make_engine(url)
        store = cls(engine, cell=cell)
        migrate(engine, cell=store.cell)
        return store

    def session(self) -> Session:
        """A session of its own, for reads the repository does not offer (the farm's)."""
        return self._session()

    def _id(self, v: int) -> bool:
        """Whether a row can have id ``v`` on this database."""
        return INT64_MIN <= v <= self._id_max

    def close(self) -> None:
        self.engine.dispose()

    # ------------------------------------------------------------------ sessions, calibrations

    def start_session(
        self,
        *,
        version: str,
        rig: str,
        scenario: str | None = None,
        seed: int | None = None,
        calibration_id: int | None = None,
        settings: dict | None = None,
    ) -> int:
        row = ServiceSession(
            cell=self.cell,
            version=version,
            rig=rig,
            scenario=scenario,
            seed=seed,
            calibration_id=calibration_id,
            settings=settings or {},
        )
        return self._add(row).id

    def end_session(self, session_id: int) -> None:
        with self._session.begin() as s:
            self._get(s, ServiceSession, session_id).stopped_at = utcnow()

    def record_calibration(
        self,
        *,
        source: str,
        T_base_fix: np.ndarray,
        T_flange_eih: np.ndarray,
        calibrated_at: dt.datetime | None = None,
        meta: dict | None = None,
    ) -> int:
        row = CalibrationRecord(
            cell=self.cell,
            source=source,
            T_base_fix=np.asarray(T_base_fix, dtype=float).tolist(),
            T_flange_eih=np.asarray(T_flange_eih, dtype=float).tolist(),
            calibrated_at=calibrated_at,
            meta=meta or {},
        )
        return self._add(row).id

    # ------------------------------------------------------------------ jobs and attempts

    def create_job(
        self, *, method: str, request: dict | None = None, session_id: int | None = None
    ) -> Job:
        job = Job(cell=self.cell, method=method, request=request or {}, session_id=session_id)
        return self._add(job)

    def update_job(self, job_id: int, *, status: str, error: str | None = None) -> Job:
        """Set a job's status; ``running`` stamps ``started_at``, an end status ``finished_at``."""
        if status not in JOB_STATUSES:
            raise ValueError(f"unknown job status {status!r}; statuses: {', '.join(JOB_STATUSES)}")
        with self._session.begin() as s:
            job = self._get(s, Job, job_id)
            job.status, job.error = status, error
            if status == "running":
                job.started_at = utcnow()
            elif status != "queued":
                job.finished_at = utcnow()
            return job

    def get_job(self, job_id: int) -> Job:
        with self._session() as s:
            return self._get(s, Job, job_id)

    def list_jobs(
        self, *, status: str | None = None, cell: str | None = None, limit: int = 100
    ) -> list[Job]:
        """The newest jobs first, of ``cell`` (None: every cell's)."""
        q = select(Job).order_by(Job.id.desc()).limit(limit)
        if status is not None:
            q = q.where(Job.status == status)
        if cell is not None:
            q = q.where(Job.cell == cell)
        with self._session() as s:
            return list(s.scalars(q))

    def record_attempt(
        self,
        *,
        method: str,
        outcome: str,
        g: Sequence[float] | None = None,
        truth: Sequence[float] | None = None,
        job_id: int | None = None,
        session_id: int | None = None,
        fruit_id: int | None = None,
        started_at: dt.datetime | None = None,
        finished_at: dt.datetime | None = None,
        detail: dict[str, Any] | None = None,
    ) -> Attempt:
        """One attempt at one fruit. ``g`` is the picking point used and ``truth`` the
        motion-capture centre (sim), both metres in the base frame; with both, ``error_mm`` is
        their distance. ``outcome`` is the controller's word for what happened (e.g.
        ``picked``, ``missed``, ``dropped``, ``refused``, ``error``). ``detail["key"]``, the
        controller's attempt id, is stored as the row's key: recording the same key again
        returns the row already stored (a retried write adds nothing)."""
        g_v = vec3(g, "g")
        t_v = vec3(truth, "truth")
        started_at = aware(started_at, "started_at") or utcnow()
        finished_at = aware(finished_at, "finished_at")
        key = (detail or {}).get("key")
        row = Attempt(
            cell=self.cell,
            key=key if isinstance(key, str) else None,
            method=method,
            outcome=outcome,
            job_id=job_id,
            session_id=session_id,
            fruit_id=fruit_id,
            started_at=started_at,
            finished_at=finished_at,
            duration_s=(finished_at - started_at).total_seconds() if finished_at else None,
            detail=detail or {},
        )
        set_points(row, g_v, t_v)
        if row.key is None:
            return self._add(row)
        try:
            return self._add(row)
        except IntegrityError:  # the key is stored: an earlier try went through
            with self._session() as s:
                found = s.scalars(select(Attempt).where(Attempt.key == row.key)).first()
            if found is None:
                raise
            log.info("attempt %s was already stored (a retried write)", row.key[:8])
            return found

    def finish_attempt(
        self,
        attempt_id: int,
        *,
        outcome: str,
        g: Sequence[float] | None = None,
        truth: Sequence[float] | None = None,
        finished_at: dt.datetime | None = None,
        detail: dict[str, Any] | None = None,
    ) -> Attempt:
        """Complete an attempt recorded when it started (outcome ``started``): its outcome,
        points and end (see :meth:`record_attempt`); ``detail`` is merged into the stored one."""
        g_v, t_v = vec3(g, "g"), vec3(truth, "truth")
        finished_at = aware(finished_at, "finished_at")
        with self._session.begin() as s:
            row = self._get(s, Attempt, attempt_id)
            row.outcome, row.finished_at = outcome, finished_at
            if finished_at is not None:
                row.duration_s = (finished_at - aware_db(row.started_at)).total_seconds()
            row.detail = {**(row.detail or {}), **(detail or {})}
            set_points(row, g_v, t_v)
            return row

    def close_interrupted(self, session_id: int | None) -> tuple[int, int]:
        """This cell's attempts still ``started`` and jobs still ``queued``/``running`` from
        its other sessions (the service died under them) become ``interrupted`` and ``failed``;
        returns how many of each. Other cells' rows are theirs: they may be running now."""
        reason = "the service stopped while it ran"
        with self._session.begin() as s:
            attempts = list(
                s.scalars(
                    select(Attempt).where(
                        Attempt.outcome == "started",
                        Attempt.cell == self.cell,
                        Attempt.session_id.is_distinct_from(session_id),
                    )
                )
            )
            for a in attempts:
                a.outcome, a.detail = "interrupted", {**(a.detail or {}), "why": reason}
            jobs = list(
                s.scalars(
                    select(Job).where(
                        Job.status.in_(("queued", "running")),
                        Job.cell == self.cell,
                        Job.session_id.is_distinct_from(session_id),
                    )
                )
            )
            for j in jobs:
                j.status, j.error, j.finished_at = "failed", reason, utcnow()
        if attempts or jobs:
            log.warning(
                "%d attempt(s) and %d job(s) of an earlier session were cut short: marked "
                "interrupted / failed",
                len(attempts),
                len(jobs),
            )
        return len(attempts), len(jobs)

    def list_attempts(self, filters: AttemptFilter | None = None) -> list[Attempt]:
        """Attempts in the order they were started, filtered (every cell's unless ``cell``)."""
        f = filters or AttemptFilter()
        q = select(Attempt).order_by(Attempt.started_at, Attempt.id)
        if f.method is not None:
            q = q.where(Attempt.method == f.method)
        if f.outcome is not None:
            q = q.where(Attempt.outcome == f.outcome)
        if f.cell is not None:
            q = q.where(Attempt.cell == f.cell)
        if f.job_id is not None:
            if not self._id(f.job_id):
                return []  # no job has an id beyond what the database holds
            q = q.where(Attempt.job_id == f.job_id)
        if f.since is not None:
            q = q.where(Attempt.started_at >= f.since)
        if f.until is not None:
            q = q.where(Attempt.started_at < f.until)
        with self._session() as s:
            limit, offset = min(f.limit, INT64_MAX), min(f.offset, INT64_MAX)
            return list(s.scalars(q.limit(limit).offset(offset)))

    # ------------------------------------------------------------------ helpers

    def _add(self, row: RowT) -> RowT:
        with self._session.begin() as s:
            s.add(row)
        return row

    def _get(self, s: Session, model: type[RowT], key: int) -> RowT:
        row = s.get(model, key) if not isinstance(key, int) or self._id(key) else None
        if row is None:
            raise NotFound(f"no {model.__tablename__[:-1]} {key}")
        return row
