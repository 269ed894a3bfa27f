"""POST /localise: the same numbers as the localisers called directly, and clear refusals."""

from __future__ import annotations

import numpy as np
import pytest

from localisation.learners import LearnedLocaliser
from localisation.localisers import GEOMETRIC, Located
from localisation.observation import Observation
from localisation.onnx.serving import OnnxLearner, save_learner
from tests.fixtures.service import offline_client, random_observation

URL = "/api/v1/localise"


def as_json(o: Observation) -> dict:
    body = {
        "c_fix": o.c_fix.tolist(),
        "c_eih": o.c_eih.tolist(),
        "T_base_fix": o.T_base_fix.tolist(),
        "T_base_eih": o.T_base_eih.tolist(),
        "ray_fix": o.ray_fix.tolist(),
        "ray_eih": o.ray_eih.tolist(),
        "radius": o.radius,
    }
    for cam in ("fix", "eih"):
        if getattr(o, f"cloud_{cam}") is not None:
            body[f"cloud_{cam}"] = getattr(o, f"cloud_{cam}").tolist()
    return body


def expected(localiser, o: Observation) -> dict:
    r = localiser.locate(o)
    if not isinstance(r, Located):
        return {"error": r.reason}
    if r.covariance is None:
        return {"g": r.g.tolist()}
    longest = np.sqrt(7.814727903251178 * np.linalg.eigvalsh(r.covariance).max())  # χ²₃(95 %)
    return {
        "g": r.g.tolist(),
        "covariance_mm2": np.round(r.covariance * 1e6, 6).tolist(),
        "reach_95_mm": round(float(longest) * 1e3, 3),
    }


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with offline_client(tmp_path_factory.mktemp("localise")) as c:
        yield c


@pytest.mark.parametrize("method", sorted(GEOMETRIC))
def test_geometric_results_equal_direct_calls(client, method):
    rng = np.random.default_rng(7)
    observations = [
        random_observation(rng, clouds=method.startswith(("sphere", "shape"))) for _ in range(5)
    ]
    body = {"method": method, "observations": [as_json(o) for o in observations]}
    r = client.post(URL, json=body)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["method"] == method
    want = [expected(GEOMETRIC[method](), o) for o in observations]
    assert body["results"] == want  # JSON carries float64 exactly
    assert all("g" in x for x in body["results"])


@pytest.mark.parametrize("n", [1, 2, 5])  # one by one (up to two), and as a batch
def test_shape_fit_gives_each_g_its_covariance_and_95_percent_reach(client, n):
    rng = np.random.default_rng(11)
    observations = [random_observation(rng, clouds=True) for _ in range(n)]
    r = client.post(
        URL, json={"method": "shape_fit", "observations": [as_json(o) for o in observations]}
    )
    assert r.status_code == 200, r.text
    for got in r.json()["results"]:
        cov = np.asarray(got["covariance_mm2"])
        assert cov.shape == (3, 3) and np.allclose(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > 0
        # mm, not m: a G from 150 points a cloud is known to a millimetre or so, not to 1e-3 mm
        assert 0.1 < got["reach_95_mm"] < 20


def test_a_batch_of_100_with_an_unusable_observation_in_the_middle(client):
    rng = np.random.default_rng(1)
    items = [as_json(random_observation(rng)) for _ in range(100)]
    items[50]["T_base_eih"] = [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    del items[51]["c_fix"]
    r = client.post(URL, json={"method": "analytical_ray", "observations": items})
    assert r.status_code == 200
    results = r.json()["results"]
    assert len(results) == 100
    assert results[50] == {"error": "T_base_eih is not a finite rigid 4×4 transform"}
    assert results[51] == {"error": "no surface point from the fixed camera"}
    assert sum("g" in x for x in results) == 98


def test_eye_in_hand_needs_only_the_eye_in_hand_camera(client):
    o = random_observation(np.random.default_rng(3))
    body = {"c_eih": o.c_eih.tolist(), "T_base_eih": o.T_base_eih.tolist()}
    r = client.post(URL, json={"method": "eye_in_hand", "observations": [body]})
    direct = GEOMETRIC["eye_in_hand"]().locate(
        Observation(c_fix=None, c_eih=o.c_eih, T_base_fix=None, T_base_eih=o.T_base_eih)
    )
    assert r.json()["results"] == [{"g": direct.g.tolist()}]


@pytest.mark.parametrize(
    ("body", "where"),
    [
        ({"method": "best", "observations": [{}]}, ["body", "method"]),
        ({"method": "analytical", "observations": []}, ["body", "observations"]),
        ({"method": "analytical", "observations": [{"c_fix": [1, 2]}]}, ["c_fix"]),
        (
            {"method": "analytical", "observations": [{"T_base_fix": [[1, 0, 0], [0, 1, 0]]}]},
            ["T_base_fix"],
        ),
        ({"method": "analytical", "observations": [{"c_eih": ["x", 0, 0]}]}, ["c_eih"]),
        ({"method": "analytical", "observations": [{"colour": "orange"}]}, ["colour"]),
    ],
)
def test_malformed_requests_get_422_naming_the_field(client, body, where):
    r = client.post(URL, json=body)
    assert r.status_code == 422
    locs = [e["loc"] for e in r.json()["detail"]]
    assert any(all(w in loc for w in where) for loc in locs), locs
    assert all(e["msg"] for e in r.json()["detail"])


def test_non_finite_numbers_are_refused(client):
    text = '{"method": "analytical", "observations": [{"c_fix": [NaN, 0, 0]}]}'
    r = client.post(URL, content=text, headers={"Content-Type": "application/json"})
    assert r.status_code == 422


def test_untrained_learner_is_a_409_that_says_how_to_train(client):
    o = as_json(random_observation(np.random.default_rng(0)))
    r = client.post(URL, json={"method": "gb", "observations": [o]})
    assert r.status_code == 409
    assert "has not been trained" in r.json()["detail"]
    assert "/api/v1/models/train" in r.json()["detail"]


def test_trained_learner_results_equal_the_onnx_learner_called_directly(tmp_path):
    rng = np.random.default_rng(5)
    train = [random_observation(rng) for _ in range(40)]
    g_true = np.array([o.c_fix + o.radius * o.T_base_fix[:3, 2] for o in train])
    folder = save_learner(LearnedLocaliser("lr").fit(train, g_true), tmp_path / "models")
    test = [random_observation(rng) for _ in range(10)]
    with offline_client(tmp_path) as c:
        r = c.post(URL, json={"method": "lr", "observations": [as_json(o) for o in test]})
    assert r.status_code == 200, r.text
    assert r.json()["results"] == [expected(OnnxLearner(folder), o) for o in test]
