"""A batch of observations gets, row by row, exactly what ``locate`` gives each row alone: the
same G to the last bit, the same refusal with the same message, for every registered method."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from localisation import geometry as g
from localisation.batch import ObservationBatch
from localisation.evaluation import METHODS
from localisation.learners import LEARNERS, LearnedLocaliser
from localisation.localisers import Located, NotLocated, locate_batch
from localisation.onnx.serving import SHIPPED_LEARNERS, save_learner
from localisation.registry import MethodRegistry
from tests.fixtures.observations import dataset
from tests.fixtures.service import random_observation


@pytest.fixture(scope="module")
def registry(tmp_path_factory):
    """Every method: the learners not shipped trained here on a small data set."""
    models = tmp_path_factory.mktemp("models")
    train, g_true = dataset(40, 0)
    for name in LEARNERS:
        if not (SHIPPED_LEARNERS / name / "meta.json").is_file():
            save_learner(LearnedLocaliser(name).fit(train, g_true), models)
    reg = MethodRegistry(models, list(METHODS))
    assert all(reg.trained(name) for name in LEARNERS)
    return reg


def spoilt(o, k: int):
    """Observation ``o`` made unusable (or nearly so) in the ``k``-th of a dozen ways."""
    T_fix, T_eih = o.T_base_fix.copy(), o.T_base_eih.copy()
    cases = [
        dict(c_fix=None),
        dict(T_base_eih=None),
        dict(c_eih=np.array([np.nan, 0.0, 0.5])),
        dict(c_eih=2 * o.T_base_eih[:3, 3] - o.c_eih),  # behind the eye-in-hand camera
        dict(T_base_fix=np.full((4, 4), 2.0)),
        dict(T_base_fix=T_fix @ np.diag([1 + 2e-4, 1, 1, 1])),  # just past is_rigid's tolerance
        dict(T_base_eih=T_eih @ np.diag([1 + 0.6e-4, 1, 1, 1])),  # within it, but near
        dict(radius=-1.0),
        dict(radius=float("nan")),
        dict(ray_fix=-o.T_base_fix[:3, 2]),  # points behind the camera
        dict(ray_eih=np.zeros(3)),
        dict(ray_fix=None, ray_eih=None),  # the optical axes stand in
        dict(c_fix=np.array([0.5, 0.0])),  # not three coordinates
        dict(T_base_fix=np.where(np.eye(4) > 0, np.inf, T_fix)),
    ]
    return replace(o, **cases[k % len(cases)])


def observations(n: int, seed: int, *, clouds: bool) -> list:
    rng = np.random.default_rng(seed)
    out = [random_observation(rng, clouds=clouds) for _ in range(n)]
    for k, i in enumerate(rng.choice(n, size=n // 3, replace=False)):
        out[i] = spoilt(out[i], k)
    return out


def same(a, b) -> bool:
    if isinstance(a, Located) and isinstance(b, Located):
        return a.method == b.method and np.array_equal(a.g, b.g)
    return isinstance(a, NotLocated) and isinstance(b, NotLocated) and a == b


@pytest.mark.parametrize("method", METHODS)
def test_a_batch_answers_each_row_as_locate_does(registry, method):
    localiser = registry.get(method)
    obs = observations(90, 3, clouds=method.startswith(("sphere", "shape")))
    one_by_one = [localiser.locate(o) for o in obs]
    batch = locate_batch(localiser, ObservationBatch.from_observations(obs))
    assert len(batch) == len(obs) and batch.method == method
    differ = [
        i
        for i, (a, b) in enumerate(zip(batch.results(), one_by_one, strict=True))
        if not same(a, b)
    ]
    assert not differ, [(batch[i], one_by_one[i]) for i in differ[:3]]
    refused = sum(isinstance(r, NotLocated) for r in one_by_one)
    assert 10 < refused < 60  # both kinds of row were there


def test_the_vector_checks_flag_every_row_the_scalar_check_refuses():
    from localisation.observation import check_observation

    obs = observations(300, 4, clouds=False)
    suspects = ObservationBatch.from_observations(obs).suspects()
    refused = np.array([check_observation(o) is not None for o in obs])
    assert np.all(suspects[refused])
    # and little else: the near-tolerance pose (1 in 14 of the spoilt) is the one extra
    assert suspects.sum() - refused.sum() <= len(obs) // 3 // 14 + 2


def test_a_row_not_finite_after_the_arithmetic_says_so():
    o = random_observation(np.random.default_rng(5))
    looking_along_x = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])
    T = g.make_transform(looking_along_x, np.array([-1e308, 0, 0]))
    far = np.array([1e308, 0, 0])
    huge = replace(o, c_fix=far, c_eih=far, T_base_fix=T, T_base_eih=T, ray_fix=None, ray_eih=None)
    batch = ObservationBatch.from_observations([o, huge, o])
    localiser = MethodRegistry(SHIPPED_LEARNERS, ["analytical"]).get("analytical")
    result = locate_batch(localiser, batch)
    refusal = NotLocated("the estimate is not finite", "analytical")
    assert result[1] == localiser.locate(huge) == refusal
    assert np.array_equal(result[0].g, localiser.locate(o).g) and np.isnan(result.g[1]).all()
