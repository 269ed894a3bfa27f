"""``POST /localise``'s fast path (app.service.api.localise_fast): a small body that would get a
200 is answered before the router with the route's bytes; anything else reaches the route, its
body intact, and gets the route's 4xx with its message."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from app.commands.bench.service import sample_observations
from app.service.api.localise_batch import compute
from app.service.api.localise_fast import PATH
from app.service.api.localise_worker import LOOP_MAX_BYTES
from app.service.main import create_app
from tests.fixtures.service import BASE, VIEWER, bearer, make_settings


class Counting:
    """Wraps the app's LocaliseWorker: how many bodies the route handed it (``run``)."""

    def __init__(self, worker: object) -> None:
        self.worker, self.runs = worker, 0

    def quick(self, raw: bytes) -> bytes | None:
        return self.worker.quick(raw)

    async def run(self, raw: bytes):
        self.runs += 1
        return await self.worker.run(raw)

    def close(self) -> None:
        self.worker.close()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    app = create_app(make_settings(tmp_path_factory.mktemp("fast"), viewer_tokens=[VIEWER]))
    counting = Counting(app.state.localise)
    app.state.localise = counting
    with TestClient(app, base_url=BASE) as client:
        yield client, counting, app.state.runtime.methods


def _body(n: int, method: str = "analytical_ray", seed: int = 3) -> bytes:
    return json.dumps({"method": method, "observations": sample_observations(n, seed)}).encode()


def _post(client: TestClient, body: bytes, **headers: str):
    return client.post(PATH, content=body, headers={"Content-Type": "application/json", **headers})


def test_the_path_is_the_routes(served):
    client, _, _ = served
    assert PATH in client.get("/api/v1/openapi.json").json()["paths"]


@pytest.mark.parametrize("method", ["analytical_ray", "sphere_fit", "eye_in_hand"])
def test_one_observation_is_answered_before_the_route_with_its_bytes(served, method):
    client, counting, registry = served
    body = _body(1, method)
    before = counting.runs
    r = _post(client, body, **bearer(VIEWER))
    assert r.status_code == 200, r.text
    assert counting.runs == before  # the route never ran
    assert r.headers["content-type"] == "application/json"
    assert r.content == compute(registry, body)[1]  # what the route would have sent


def test_a_body_the_route_must_judge_reaches_it_whole(served):
    client, counting, registry = served
    cases = [
        (_body(1), {}),  # no token: the route's 401
        (_body(1).replace(b'"analytical_ray"', b'"nope"'), bearer(VIEWER)),  # unknown: 422
        (_body(1).replace(b"[", b"[[", 1), bearer(VIEWER)),  # malformed
        (_body(40), bearer(VIEWER)),  # past the event loop's size: a thread
    ]
    assert len(cases[-1][0]) > LOOP_MAX_BYTES
    statuses = []
    for body, headers in cases:
        before = counting.runs
        r = _post(client, body, **headers)
        statuses.append(r.status_code)
        assert "detail" in r.json() or r.status_code == 200
        assert counting.runs == before + (r.status_code != 401)  # the route got the body
    assert statuses == [401, 422, 422, 200]
    assert (
        _post(client, cases[-1][0], **bearer(VIEWER)).content == compute(registry, cases[-1][0])[1]
    )


def test_a_learner_is_loaded_by_the_route_then_answered_fast(served):
    client, counting, registry = served
    body = _body(1, "adaboost")  # the shipped learner, not loaded until asked for
    assert not registry.ready("adaboost")
    runs = []
    for _ in range(2):
        before = counting.runs
        r = _post(client, body, **bearer(VIEWER))
        assert r.status_code == 200, r.text
        runs.append(counting.runs - before)
    assert runs == [1, 0]  # loaded in the route's thread, then off the event loop's fast path
    assert registry.ready("adaboost")


def test_another_content_type_takes_the_routes_way(served):
    client, counting, _ = served
    before = counting.runs
    r = client.post(
        PATH, content=_body(1), headers={"Content-Type": "text/plain", **bearer(VIEWER)}
    )
    assert counting.runs == before  # FastAPI refuses it before the route's body is read
    assert r.status_code == 422, r.text  # the 422 echoes the unparsed bytes as text (a 500 before)
    assert r.json()["detail"][0]["input"].startswith('{"method": "analytical_ray"')


def test_a_wrong_verb_is_the_routers_405(served):
    client, _, _ = served
    assert client.put(PATH, content=_body(1), headers=bearer(VIEWER)).status_code == 405
