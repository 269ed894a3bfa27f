"""The store's tables (SQLAlchemy 2.0): service sessions, calibrations, harvest jobs and their
attempts, data sets and trained models, and the farm's cells.

Every row carries the ``cell`` (``PICKPOINT_CELL_ID``) that wrote it, so that the cells of a
farm share one database (README "Farm"); ``cells`` holds one heartbeat row per cell.

Times are UTC (:class:`UTCDateTime` gives them back timezone-aware on every backend); positions
are metres in the base frame, errors millimetres (``error_mm``), durations seconds. A change
here needs an Alembic revision in ``migrations/versions/`` (the schema test compares them).
"""

from __future__ import annotations

import datetime as dt
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator):
    """Aware UTC datetimes in, aware UTC datetimes out (SQLite keeps no zone: it gets naive UTC;
    PostgreSQL's ``timestamptz`` gets the aware time, whatever the server's time zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value.isoformat()} given to the store; use UTC")
        utc = value.astimezone(dt.UTC)
        return utc.replace(tzinfo=None) if dialect.name == "sqlite" else utc

    def process_result_value(
        self, value: dt.datetime | None, dialect: Dialect
    ) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar = {
        dict[str, Any]: JSON,
        list[Any]: JSON,
        dt.datetime: UTCDateTime,
    }


CELL_LENGTH = 64  # settings.CELL_ID_PATTERN


def cell_column() -> Mapped[str]:
    """The cell that wrote the row (indexed: the farm's queries filter on it)."""
    return mapped_column(String(CELL_LENGTH), index=True)


class CellRecord(Base):
    """A cell of the farm: its heartbeat (``last_seen``), where its dashboard is, its state."""

    __tablename__ = "cells"

    id: Mapped[str] = mapped_column(String(CELL_LENGTH), primary_key=True)
    url: Mapped[str | None] = mapped_column(Text)
    version: Mapped[str] = mapped_column(String(40))
    rig: Mapped[str] = mapped_column(String(10))
    state: Mapped[str] = mapped_column(String(40))
    session_id: Mapped[int | None]
    started_at: Mapped[dt.datetime]
    last_seen: Mapped[dt.datetime]


class ServiceSession(Base):
    """One run of ``pickpoint serve``."""

    __tablename__ = "sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    cell: Mapped[str] = cell_column()
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    stopped_at: Mapped[dt.datetime | None]
    version: Mapped[str] = mapped_column(String(40))
    rig: Mapped[str] = mapped_column(String(10))
    scenario: Mapped[str | None] = mapped_column(String(200))
    seed: Mapped[int | None]
    calibration_id: Mapped[int | None] = mapped_column(ForeignKey("calibrations.id"))
    settings: Mapped[dict[str, Any]] = mapped_column(default=dict)


class CalibrationRecord(Base):
    """A calibration the service used: transforms as nested lists (4×4, metres)."""

    __tablename__ = "calibrations"

    id: Mapped[int] = mapped_column(primary_key=True)
    cell: Mapped[str] = cell_column()
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    source: Mapped[str] = mapped_column(Text)
    calibrated_at: Mapped[dt.datetime | None]
    T_base_fix: Mapped[list[Any]]
    T_flange_eih: Mapped[list[Any]]
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)


class Job(Base):
    """A harvest job (the controller creates and updates these)."""

    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(primary_key=True)
    cell: Mapped[str] = cell_column()
    session_id: Mapped[int | None] = mapped_column(ForeignKey("sessions.id"))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    started_at: Mapped[dt.datetime | None]
    finished_at: Mapped[dt.datetime | None]
    status: Mapped[str] = mapped_column(String(20), default="queued", index=True)
    method: Mapped[str] = mapped_column(String(40))
    request: Mapped[dict[str, Any]] = mapped_column(default=dict)
    error: Mapped[str | None] = mapped_column(Text)


class Attempt(Base):
    """One attempt at one fruit: the picking point used, the outcome, and (sim) the truth."""

    __tablename__ = "attempts"

    id: Mapped[int] = mapped_column(primary_key=True)
    cell: Mapped[str] = cell_column()
    # the controller's attempt key (uuid4 hex): a write retried after a lost answer finds it
    key: Mapped[str | None] = mapped_column(String(32), unique=True, index=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"), index=True)
    session_id: Mapped[int | None] = mapped_column(ForeignKey("sessions.id"))
    method: Mapped[str] = mapped_column(String(40), index=True)
    outcome: Mapped[str] = mapped_column(String(40), index=True)
    fruit_id: Mapped[int | None]
    g_x: Mapped[float | None] = mapped_column(Float)
    g_y: Mapped[float | None] = mapped_column(Float)
    g_z: Mapped[float | None] = mapped_column(Float)
    truth_x: Mapped[float | None] = mapped_column(Float)
    truth_y: Mapped[float | None] = mapped_column(Float)
    truth_z: Mapped[float | None] = mapped_column(Float)
    error_mm: Mapped[float | None] = mapped_column(Float)
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)
    finished_at: Mapped[dt.datetime | None]
    duration_s: Mapped[float | None] = mapped_column(Float)
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)


class DatasetRecord(Base):
    """A collected data set (a folder written by ``pickpoint collect``)."""

    __tablename__ = "datasets"
    # a name is the cell's own folder
    __table_args__ = (UniqueConstraint("cell", "name", name="uq_datasets_cell_name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    cell: Mapped[str] = cell_column()
    name: Mapped[str] = mapped_column(String(200))
    path: Mapped[str] = mapped_column(Text)
    n_samples: Mapped[int] = mapped_column(Integer)
    scenario: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)


class TrainedModel(Base):
    """A learner trained by the service (saved under the models folder)."""

    __tablename__ = "trained_models"

    id: Mapped[int] = mapped_column(primary_key=True)
    cell: Mapped[str] = cell_column()
    method: Mapped[str] = mapped_column(String(40), index=True)
    dataset_id: Mapped[int | None] = mapped_column(ForeignKey("datasets.id"))
    path: Mapped[str] = mapped_column(Text)
    n_samples: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
