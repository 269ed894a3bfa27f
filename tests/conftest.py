"""Shared test fixtures.

Real reference files (never committed) live in ``../shared/reference/real/`` beside the
checkout, or wherever ``PICKPOINT_REAL_DATA`` points; tests that need them skip when absent.
"""

from __future__ import annotations

import ast
import functools
import os
import threading
from pathlib import Path

import pytest
from hypothesis import settings

from tests.fixtures.rig import TEST_RIG_HOST, TEST_RIG_PORT

# Property tests check correctness, not speed: hypothesis's default 200 ms per example fails
# them on a loaded machine (the suite's rig shares its two cores). Timing is measured in
# benchmarks instead.
settings.register_profile("pickpoint", deadline=None)
settings.load_profile("pickpoint")


def _serialise_ast_parse() -> None:
    """Let one thread at a time build an AST.

    CPython 3.11 keeps the AST constructor's recursion depth per interpreter, not per thread, so
    two threads parsing at once can fail with "SystemError: AST constructor recursion depth
    mismatch" (the race behind python/cpython#106905). The suite parses from several
    threads: pytest rewrites modules imported late, and 3.11's traceback module parses source
    to place its carets whenever a service thread logs an exception. CI failed on exactly that.
    """
    lock = threading.RLock()
    parse = ast.parse

    @functools.wraps(parse)
    def serialised(*args, **kwargs):
        with lock:
            return parse(*args, **kwargs)

    ast.parse = serialised


_serialise_ast_parse()

ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = Path(
    os.environ.get("PICKPOINT_REAL_DATA", ROOT.parent / "shared" / "reference" / "real")
)


@pytest.fixture(scope="session", autouse=True)
def _recordings_elsewhere(tmp_path_factory):
    """Commands record by default: in the tests, into a temporary folder, not the checkout."""
    old = os.environ.get("PICKPOINT_RECORDINGS_DIR")
    os.environ["PICKPOINT_RECORDINGS_DIR"] = str(tmp_path_factory.mktemp("recordings"))
    yield
    if old is None:
        os.environ.pop("PICKPOINT_RECORDINGS_DIR", None)
    else:
        os.environ["PICKPOINT_RECORDINGS_DIR"] = old


@pytest.fixture
def real_file():
    """Path to a file in the real reference data, skipping the test when it is absent."""

    def get(name: str) -> Path:
        path = REAL_DATA / name
        if not path.is_file():
            pytest.skip(f"real reference file {path} is absent")
        return path

    return get


@pytest.fixture(scope="session")
def rig(tmp_path_factory):
    """The real rig process (``pickpoint sim``) on the default scenario, for the session."""
    from robot.sim.process import sim_rig

    log_file = tmp_path_factory.mktemp("rig") / "rig.log"
    with sim_rig("default", host=TEST_RIG_HOST, port=TEST_RIG_PORT, log_file=log_file) as r:
        yield r
