import numpy as np
import pytest

from localisation.learners import LearnedLocaliser
from localisation.localisers import Located, NotLocated
from tests.fixtures.observations import LEARNER_PARAMS, dataset, make_obs


@pytest.mark.parametrize("name", LEARNER_PARAMS)
def test_learners_fit_and_locate(name):
    train, g_train = dataset(80, 0)
    test, g_test = dataset(20, 1)
    model = LearnedLocaliser(name).fit(train, g_train)
    errs = []
    for o, g in zip(test, g_test, strict=True):
        res = model.locate(o)
        assert isinstance(res, Located) and res.method == name
        errs.append(np.linalg.norm(res.g - g))
    # linear learners recover the offset almost exactly; trees and the MLP are coarser
    limit = 0.004 if name in {"lr", "svr", "adaboost", "bagging_lr", "learned_full"} else 0.05
    assert np.median(errs) < limit, f"{name}: {np.median(errs) * 1e3:.1f} mm"


def test_an_untrained_learner_refuses_and_bad_input_is_refused():
    assert isinstance(LearnedLocaliser("lr").locate(make_obs()), NotLocated)
    train, g = dataset(20, 0)
    model = LearnedLocaliser("lr").fit(train, g)
    res = model.locate(make_obs(c_fix=None))
    assert isinstance(res, NotLocated) and "fixed camera" in res.reason
    with pytest.raises(ValueError, match="unknown learner"):
        LearnedLocaliser("xgboost")
    with pytest.raises(ValueError, match="training observation 0 is unusable"):
        LearnedLocaliser("lr").fit([make_obs(c_eih=None)], np.zeros((1, 3)))
