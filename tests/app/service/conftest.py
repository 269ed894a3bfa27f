"""The service tests' servers. ``mosquitto``: a real broker for one test
(tests/fixtures/mosquitto.py). ``db_url`` runs a test on both engines, SQLite (a file
in the test's folder) and PostgreSQL (a fresh database on a real server, see
tests/fixtures/postgres.py, started once for the session)."""

from __future__ import annotations

import itertools

import pytest

from tests.fixtures.mosquitto import running_broker
from tests.fixtures.postgres import postgres_server

_names = itertools.count()


@pytest.fixture(scope="session")
def pg_server():
    """A real PostgreSQL server for the session (skips, or fails in CI, without one)."""
    with postgres_server() as server:
        yield server


@pytest.fixture
def pg_url(pg_server):
    """A fresh PostgreSQL database for one test, dropped after."""
    name = f"pickpoint_test_{next(_names)}"
    url = pg_server.create_database(name)
    yield url
    pg_server.drop_database(name)


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """The URL of an empty database, once per engine."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path}/pickpoint.db"
    return request.getfixturevalue("pg_url")


@pytest.fixture
def mosquitto(tmp_path):
    with running_broker(tmp_path / "mosquitto") as broker:
        yield broker
