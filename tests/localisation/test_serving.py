import numpy as np
import pytest

from localisation import geometry as g
from localisation.learners import LEARNERS, LearnedLocaliser
from localisation.localisers import NotLocated
from localisation.observation import Observation
from localisation.serving import OnnxLearner, load_learner, save_learner
from tests.localisation.test_learners import dataset
from tests.localisation.test_localisers import make_obs


@pytest.mark.parametrize("name", LEARNERS)
def test_saved_learner_predicts_like_the_fitted_one(tmp_path, name):
    train, g = dataset(60, 0)
    test, _ = dataset(10, 1)
    learner = LearnedLocaliser(name).fit(train, g)
    folder = save_learner(learner, tmp_path)
    expected = learner.predict(test)
    np.testing.assert_allclose(load_learner(folder).predict(test), expected, atol=1e-12)
    onnx = OnnxLearner(folder)
    # float32 inside ONNX: a few hundredths of a millimetre
    np.testing.assert_allclose(onnx.predict(test), expected, atol=5e-5)
    np.testing.assert_allclose(onnx.locate(test[0]).g, expected[0], atol=5e-5)
    assert isinstance(onnx.locate(make_obs(c_eih=None)), NotLocated)


def test_unfitted_learners_are_not_saved(tmp_path):
    with pytest.raises(ValueError, match="not fitted"):
        save_learner(LearnedLocaliser("lr"), tmp_path)


def test_shipped_learners_load_and_predict():
    from localisation.serving import SHIPPED_LEARNERS, load_localisers

    names = sorted(p.name for p in SHIPPED_LEARNERS.iterdir() if (p / "meta.json").is_file())
    assert {"adaboost", "lr", "learned_full"} <= set(names)
    locs = load_localisers(names)
    G = np.array([0.55, 0.0, 0.5])
    T_fix = g.look_at(np.array([-0.15, 0.0, 1.15]), G)
    T_eih = g.look_at(G + np.array([-0.3, 0.0, 0.0]), G)
    obs = Observation(
        c_fix=G - 0.035 * T_fix[:3, 2],
        c_eih=G - 0.035 * T_eih[:3, 2],
        T_base_fix=T_fix,
        T_base_eih=T_eih,
        ray_fix=T_fix[:3, 2],
        ray_eih=T_eih[:3, 2],
    )
    for name, loc in locs.items():
        r = loc.locate(obs)
        assert r, (name, r)
        assert np.linalg.norm(r.g - G) < 0.05, name  # trained on the cell: near the truth
