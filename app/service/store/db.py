"""The database: an engine from a URL (SQLite in WAL mode, or PostgreSQL unchanged) and the
Alembic migrations applied to it.

``alembic.ini`` at the repository root points the ``alembic`` command at the same migrations
(``alembic upgrade head``, ``alembic revision --autogenerate -m ...``); the service applies
them itself at start with :func:`migrate`.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.engine.interfaces import DBAPIConnection

if TYPE_CHECKING:  # imported where it runs: only migrating needs Alembic
    from alembic.config import Config

log = logging.getLogger(__name__)

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
SQLITE_BUSY_TIMEOUT_MS = 5000
# PostgreSQL advisory lock held while migrating, so that cells starting together against one
# database migrate one after the other (the others then find it current)
MIGRATION_LOCK = 0x70_69_63_6B  # "pick"


def make_engine(url: str) -> Engine:
    """An engine for ``url``; a SQLite file's folder is created, and every SQLite connection
    uses WAL (readers never wait for the writer), foreign keys and a busy timeout."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True)
    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, connect_args={"check_same_thread": False})

    @event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_connection: DBAPIConnection, _record: object) -> None:
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        finally:
            cursor.close()

    return engine


def alembic_config(url: str | None = None) -> Config:
    """An Alembic config for the packaged migrations (no ini file needed)."""
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    if url is not None:
        cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def migrate(engine: Engine, *, cell: str | None = None) -> None:
    """Bring the database to the newest revision (a no-op when it is current). ``cell`` is the
    migrating cell's id: rows from before the farm's revision (0002) get it (default: the
    settings')."""
    from alembic import command

    cfg = alembic_config()
    with engine.begin() as connection:
        if connection.dialect.name == "postgresql":  # released when this transaction ends
            connection.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": MIGRATION_LOCK})
        cfg.attributes["connection"] = connection
        cfg.attributes["cell"] = cell
        command.upgrade(cfg, "head")
    log.info("database %s at the newest revision", engine.url.render_as_string(hide_password=True))
