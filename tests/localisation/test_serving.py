import numpy as np
import pytest

from localisation.learners import LEARNERS, LearnedLocaliser
from localisation.localisers import NotLocated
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
