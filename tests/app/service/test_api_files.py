"""Recordings (listing, download, path traversal), calibration files, training through the API."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.service.open_cell import CellUnavailable, load_calibration_info
from localisation.dataset import DatasetWriter, Sample
from robot.calibration.record import CalibrationRecord
from robot.cell import Calibration
from tests.fixtures.service import bearer, offline_client, random_observation

OPERATOR = "operator-token-for-files-0123"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("files")
    rec = tmp / "recordings"
    rec.mkdir()
    (rec / "session-1.rrd").write_bytes(b"RRF2" + bytes(range(256)))
    (rec / ".hidden").write_text("not listed")
    (tmp / "secret.txt").write_text("outside the recordings folder")
    with offline_client(tmp) as c:
        yield c


def test_recordings_are_listed_and_downloaded(client):
    listed = client.get("/api/v1/recordings").json()["recordings"]
    assert [(r["name"], r["size_bytes"]) for r in listed] == [("session-1.rrd", 260)]
    r = client.get("/api/v1/recordings/session-1.rrd")
    assert r.status_code == 200 and r.content == b"RRF2" + bytes(range(256))
    assert "session-1.rrd" in r.headers["content-disposition"]


@pytest.mark.parametrize(
    ("name", "status"),
    [
        ("..%2Fsecret.txt", 400),
        ("../secret.txt", 404),  # normalised away by the client: /api/v1/secret.txt
        ("%2e%2e%2fsecret.txt", 400),
        ("sub%2F..%2F..%2Fsecret.txt", 400),
        ("%2Fetc%2Fpasswd", 400),
        ("..", 404),  # /api/v1/recordings/.. is /api/v1/
        ("%2E%2E", 400),
        (".hidden", 400),
        ("missing.rrd", 404),
    ],
)
def test_path_traversal_is_refused(client, name, status):
    r = client.get(f"/api/v1/recordings/{name}")
    assert r.status_code == status, (name, r.text)
    assert b"outside the recordings folder" not in r.content


def test_the_newest_calibrations_are_used_and_named(tmp_path):
    T_fix = np.eye(4)
    T_fix[:3, 3] = [-0.15, 0.0, 1.15]
    nominal = Calibration(np.eye(4), np.eye(4), "scenario nominal (uncalibrated)")
    CalibrationRecord("fixed", T_fix, "pnp", {}).save(tmp_path / "fixed.json")
    info = load_calibration_info(tmp_path, nominal)
    assert np.array_equal(info.calibration.T_base_fix, T_fix)
    assert "fixed.json" in info.calibration.source and "eye-in-hand: scenario nominal" in (
        info.calibration.source
    )
    assert info.calibrated_at is not None and info.calibrated_at.tzinfo is not None
    with pytest.raises(CellUnavailable, match=r"needs both calibrations.*eye_in_hand"):
        load_calibration_info(tmp_path, None)  # a real cell has no nominal to fall back on


def write_dataset(folder, n=30, seed=0):
    rng = np.random.default_rng(seed)
    writer = DatasetWriter(folder, {"scenario": "synthetic"})
    for _ in range(n):
        o = random_observation(rng)
        g_true = o.c_fix + o.radius * o.T_base_fix[:3, 2]
        writer.add(Sample(o, g_true, 0, (0.9, 0.9), (1.0, 0.4), o.radius))
    writer.close()


def test_training_through_the_api_serves_the_model_at_once(tmp_path):
    write_dataset(tmp_path / "data" / "synthetic")
    with offline_client(tmp_path, operator_tokens=[OPERATOR], methods="analytical,bagging_lr") as c:
        auth = bearer(OPERATOR)
        before = c.get("/api/v1/models", headers=auth).json()
        assert not next(m for m in before["learners"] if m["method"] == "bagging_lr")["trained"]
        r = c.post(
            "/api/v1/models/train",
            json={"method": "bagging_lr", "dataset": "synthetic"},
            headers=auth,
        )
        assert r.status_code == 202, r.text
        task = r.json()["id"]
        for _ in range(600):
            tasks = c.get("/api/v1/models", headers=auth).json()["tasks"]
            if tasks[0]["status"] in ("done", "failed"):
                break
            time.sleep(0.1)
        assert tasks[0]["id"] == task and tasks[0]["status"] == "done", tasks
        assert tasks[0]["n_samples"] == 30
        learner = next(
            m
            for m in c.get("/api/v1/models", headers=auth).json()["learners"]
            if m["method"] == "bagging_lr"
        )
        assert (
            learner["trained"] and learner["dataset"] == "synthetic" and learner["n_samples"] == 30
        )
        o = random_observation(np.random.default_rng(99))
        obs = {
            "c_fix": o.c_fix.tolist(),
            "c_eih": o.c_eih.tolist(),
            "T_base_fix": o.T_base_fix.tolist(),
            "T_base_eih": o.T_base_eih.tolist(),
        }
        r = c.post(
            "/api/v1/localise", json={"method": "bagging_lr", "observations": [obs]}, headers=auth
        )
        g = np.array(r.json()["results"][0]["g"])
        assert np.linalg.norm(g - (o.c_fix + o.radius * o.T_base_fix[:3, 2])) < 0.01
        bad = {"method": "lr", "dataset": "../data"}
        assert c.post("/api/v1/models/train", json=bad, headers=auth).status_code == 422
        assert (
            c.post(
                "/api/v1/models/train",
                json={"method": "analytical", "dataset": "synthetic"},
                headers=auth,
            ).status_code
            == 422
        )
