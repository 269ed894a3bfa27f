"""Bad input never gives a 500: integers beyond what the store holds, times at the ends of the
calendar, strings no UTF-8 reply can carry, huge or deeply nested bodies, and a corrupt model
file. Each gets a 4xx naming the field (or, for a corrupt model, a listing that says why)."""

from __future__ import annotations

import datetime as dt
import json

import pytest
from fastapi.testclient import TestClient

from app.service.api.errors import MAX_ECHO_CHARS, MAX_ERRORS
from app.service.main import create_app
from app.service.store import AttemptFilter, NotFound, Store
from tests.fixtures.service import make_settings

BEYOND_INT64 = 2**63
T0 = dt.datetime(2026, 6, 1, 8, 0, tzinfo=dt.UTC)


def serve(settings) -> TestClient:
    """A client that gets the 500 as a reply, not as the exception (the point here)."""
    app = create_app(settings)
    return TestClient(app, base_url="http://127.0.0.1", raise_server_exceptions=False)


@pytest.fixture
def client(tmp_path):
    with serve(make_settings(tmp_path)) as c:
        yield c


def post_json(client, path, text: str):
    return client.post(path, content=text.encode(), headers={"content-type": "application/json"})


@pytest.mark.parametrize(
    "query, field",
    [
        (f"offset={BEYOND_INT64}", "offset"),
        (f"job_id={BEYOND_INT64}", "job_id"),
        (f"job_id={-BEYOND_INT64 - 1}", "job_id"),
        ("job_id=0", "job_id"),
    ],
)
def test_harvest_integers_beyond_the_store_are_422_naming_the_field(client, query, field):
    r = client.get(f"/api/v1/harvests?{query}")
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["query", field]


def test_a_job_id_beyond_64_bits_is_no_such_job(client):
    r = client.get(f"/api/v1/harvest/jobs/{BEYOND_INT64}")
    assert r.status_code == 404 and str(BEYOND_INT64) in r.json()["detail"]
    assert client.get(f"/api/v1/harvest/jobs/{-BEYOND_INT64 * 10}").status_code == 404


def test_the_store_finds_nothing_beyond_64_bits_rather_than_overflowing(tmp_path):
    store = Store.open(f"sqlite:///{tmp_path}/s.db")
    job = store.create_job(method="lr")
    store.record_attempt(method="lr", outcome="picked", job_id=job.id)
    with pytest.raises(NotFound):
        store.get_job(BEYOND_INT64)
    assert store.list_attempts(AttemptFilter(job_id=BEYOND_INT64)) == []
    assert store.list_attempts(AttemptFilter(offset=BEYOND_INT64 * 4)) == []
    assert len(store.list_attempts(AttemptFilter(job_id=job.id, limit=BEYOND_INT64))) == 1
    store.close()


@pytest.mark.parametrize(
    "query, count",
    [
        ("since=0001-01-01T00:00:00%2B01:00", 2),  # before datetime's first instant in UTC
        ("since=9999-12-31T23:59:59-01:00", 0),  # after its last
        ("until=9999-12-31T23:59:59-01:00", 2),
        ("until=0001-01-01T00:00:00%2B14:00", 0),
        ("since=0001-01-01T00:00:00", 2),
        ("until=9999-12-31T23:59:59.999999", 2),
    ],
)
def test_times_at_the_ends_of_the_calendar_select_as_bounds_should(client, query, count):
    store = client.app.state.runtime.store
    for k in range(2):
        store.record_attempt(method="lr", outcome="picked", started_at=T0 + dt.timedelta(minutes=k))
    r = client.get(f"/api/v1/harvests?{query}")
    assert r.status_code == 200, r.text
    assert r.json()["count"] == count


def test_a_lone_surrogate_in_a_body_is_a_422_the_reply_can_carry(client):
    r = post_json(client, "/api/v1/localise", '{"method": "\\ud800", "observations": []}')
    assert r.status_code == 422
    body = json.loads(r.content.decode("utf-8"))  # valid UTF-8 JSON
    first = body["detail"][0]
    assert first["loc"] == ["body", "method"] and first["input"] == "\\ud800"
    # one in a key of a strict body: the key is echoed
    body = '{"method": "lr", "dataset": "d", "\\udfff": 1}'
    r = post_json(client, "/api/v1/models/train", body)
    assert r.status_code == 422
    assert r.json()["detail"][0]["input"] == "\\udfff"


def test_a_huge_bad_body_is_not_echoed_back(client):
    huge = "a" * 200_000
    body = {"method": huge, "observations": {"cloud": list(range(100_000))}}
    r = post_json(client, "/api/v1/localise", json.dumps(body))
    assert r.status_code == 422
    assert len(r.content) < 2000  # the message lists the methods
    echoed = {tuple(e["loc"]): e["input"] for e in r.json()["detail"]}
    assert echoed[("body", "method")] == huge[:200] + "…"
    # a list or object: the start of its JSON
    assert (
        echoed[("body", "observations")] == json.dumps(body["observations"])[:MAX_ECHO_CHARS] + "…"
    )


def test_thousands_of_errors_come_back_as_the_first_few_and_a_count(client):
    cloud = [["x", "y", "z"]] * 2000
    body = {"method": "analytical", "observations": [{"cloud_fix": cloud}]}
    r = post_json(client, "/api/v1/localise", json.dumps(body))
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert len(detail) == MAX_ERRORS + 1
    assert detail[0]["loc"] == ["body", "observations", 0, "cloud_fix", 0, 0]
    assert detail[-1] == {
        "type": "too_many_errors",
        "loc": [],
        "msg": f"{6000 - MAX_ERRORS} more errors not shown",
    }
    assert len(r.content) < 20_000


@pytest.mark.parametrize("depth", [10, 600, 900])
def test_a_deeply_nested_body_is_a_422(client, depth):
    nested = "[" * depth + "]" * depth
    r = post_json(client, "/api/v1/localise", f'{{"method": "lr", "observations": {nested}}}')
    assert r.status_code == 422, r.text[:300]
    assert r.json()["detail"][0]["loc"][:2] == ["body", "observations"]


def test_nan_in_a_body_is_echoed_as_a_string(client):
    r = post_json(client, "/api/v1/localise", '{"method": "analytical", "observations": NaN}')
    assert r.status_code == 422 and r.json()["detail"][0]["input"] == "nan"


CORRUPT = {
    "lr": (b"{not json", "cannot be read as JSON"),
    "adaboost": (b"[1, 2]", "holds a JSON list, not an object"),
    "dt": (b'{"saved": "\xff\xfe"}', "cannot be read as JSON"),  # not UTF-8
    "svr": (b'{"training": {"n_samples": "many"}}', "n_samples"),
    "mlp": (b'{"evaluation": {"med_mm": NaN}}', "med_mm"),
    "rf": (b'{"evaluation": [3.1]}', "'evaluation' is a JSON list"),
}


def test_a_corrupt_model_is_listed_as_broken_with_the_reason(tmp_path, caplog):
    from localisation.learners import LEARNERS

    corrupt = {m: v for m, v in CORRUPT.items() if m in LEARNERS}
    assert len(corrupt) == len(CORRUPT), f"learner names changed: {LEARNERS}"
    for method, (content, _) in corrupt.items():
        (tmp_path / "models" / method).mkdir(parents=True)
        (tmp_path / "models" / method / "meta.json").write_bytes(content)
    with serve(make_settings(tmp_path)) as c:
        r = c.get("/api/v1/models")
        assert r.status_code == 200, r.text
        learners = {x["method"]: x for x in r.json()["learners"]}
        for method, (_, why) in corrupt.items():
            entry = learners[method]
            assert entry["trained"] is False and entry["path"].endswith(method), entry
            assert "meta.json" in entry["broken"] and why in entry["broken"], entry
        # serving it is refused as untrained, with the same cause
        obs = {"c_fix": [0.5, 0, 0.5], "c_eih": [0.5, 0, 0.5]}
        r = c.post("/api/v1/localise", json={"method": "lr", "observations": [obs]})
        assert r.status_code == 409 and "cannot be read as JSON" in r.json()["detail"]
    assert any("not usable" in m for m in caplog.messages)


@pytest.mark.parametrize(
    "body", [b'{"method": "analytical", "observations": [\xff]}', b"\xff\xfe\x00"]
)
def test_a_body_that_is_not_utf8_is_a_422_saying_so(client, body):
    """Found by schemathesis: the fallback parser raised UnicodeDecodeError, a 500."""
    r = client.post("/api/v1/localise", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert "not UTF-8" in r.json()["detail"][0]["ctx"]["error"]
