"""The spec's operation ids are ``<router>_<name>``, one tag per router: what a generated
client calls its functions, so a change here is a change to every client."""

from __future__ import annotations

import re

import pytest
from fastapi import FastAPI

from app.service.main import operation_id
from tests.fixtures.service import offline_client

ID = re.compile(r"^[a-z]+_[a-z_]+$")

# Every operation of the spec; an id changes only on purpose (clients break).
IDS = {
    ("get", "/health"): "status_health",
    ("get", "/state"): "status_state",
    ("get", "/cameras/{name}/frame.jpg"): "cameras_frame",
    ("get", "/cameras/{name}/stream.mjpg"): "cameras_stream",
    ("get", "/fruits"): "localisation_fruits",
    ("post", "/localise"): "localisation_localise",
    ("get", "/harvests"): "harvests_list",
    ("get", "/harvests/counts"): "harvests_counts",
    ("get", "/harvest/jobs"): "jobs_list",
    ("post", "/harvest/jobs"): "jobs_create",
    ("get", "/harvest/jobs/{job_id}"): "jobs_get",
    ("post", "/harvest/jobs/{job_id}/cancel"): "jobs_cancel",
    ("post", "/harvest/resume"): "jobs_resume",
    ("get", "/models"): "models_list",
    ("post", "/models/train"): "models_train",
    ("get", "/calibration"): "calibration_get",
    ("get", "/recordings"): "recordings_list",
    ("get", "/recordings/{name}"): "recordings_download",
    ("get", "/scene"): "scene_get",
    ("post", "/stop"): "motion_stop",
    ("post", "/home"): "motion_home",
    ("post", "/session"): "session_create",
    ("get", "/farm/cells"): "farm_cells",
    ("get", "/metrics"): "metrics_scrape",
}


@pytest.fixture(scope="module")
def operations(tmp_path_factory) -> dict[tuple[str, str], dict]:
    """(method, path under /api/v1) → operation, from the spec the running service serves."""
    with offline_client(tmp_path_factory.mktemp("openapi")) as c:
        spec = c.get("/api/v1/openapi.json").json()
    return {
        (method, path.removeprefix("/api/v1")): op
        for path, ops in spec["paths"].items()
        for method, op in ops.items()
    }


def test_every_operation_has_a_readable_unique_id_and_one_tag_its_prefix(operations):
    ids = [op["operationId"] for op in operations.values()]
    assert [i for i in ids if not ID.match(i)] == []
    assert len(set(ids)) == len(ids)
    for key, op in operations.items():
        assert len(op.get("tags", [])) == 1, key
        assert op["operationId"].startswith(op["tags"][0] + "_"), key


def test_the_ids_are_exactly_the_published_ones(operations):
    got = {key: op["operationId"] for key, op in operations.items()}
    assert got == IDS


def test_a_route_without_a_tag_keeps_its_name():
    app = FastAPI(generate_unique_id_function=operation_id)

    @app.get("/a", tags=["things"], name="list")
    def a() -> None: ...

    @app.get("/b", include_in_schema=False)
    def b() -> None: ...

    assert [r.unique_id for r in app.routes if r.path in ("/a", "/b")] == ["things_list", "b"]
