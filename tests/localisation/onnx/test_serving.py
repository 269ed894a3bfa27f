import numpy as np
import pytest

from localisation import geometry as g
from localisation.learners import LearnedLocaliser, axis_features
from localisation.localisers import NotLocated
from localisation.observation import Observation
from localisation.onnx.serving import OnnxLearner, load_learner, save_learner
from localisation.onnx.trees import split_points
from tests.fixtures.observations import LEARNER_PARAMS, dataset, make_obs


def random_observations(train, n, seed):
    """Surface points uniform over the training points' range and 10 % beyond it, rays
    tilted at random: inputs where the learners' pieces (splits, members' order) all vary."""
    rng = np.random.default_rng(seed)
    out = []
    for cam in ("fix", "eih"):
        pts = np.array([o.point(cam) for o in train])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.1 * (hi - lo)
        out.append(rng.uniform(lo - pad, hi + pad, (n, 3)))
    T_fix, T_eih = train[0].T_base_fix, train[0].T_base_eih
    return [
        Observation(
            c_fix,
            c_eih,
            T_fix,
            T_eih,
            ray_fix=T_fix[:3, 2] + rng.normal(0, 0.05, 3),
            ray_eih=T_eih[:3, 2] + rng.normal(0, 0.05, 3),
        )
        for c_fix, c_eih in zip(*out, strict=True)
    ]


@pytest.mark.parametrize("name", LEARNER_PARAMS)
def test_saved_learner_predicts_like_the_fitted_one(tmp_path, name):
    train, g = dataset(60, 0)
    test = random_observations(train, 300, 1)
    learner = LearnedLocaliser(name).fit(train, g)
    folder = save_learner(learner, tmp_path)
    expected = learner.predict(test)
    np.testing.assert_allclose(load_learner(folder).predict(test), expected, atol=1e-12)
    onnx = OnnxLearner(folder)
    # float64 throughout and every split as scikit-learn's: equal to rounding (1e-6 mm)
    np.testing.assert_allclose(onnx.predict(test), expected, rtol=0, atol=1e-9)
    one_by_one = np.array([onnx.predict([o])[0] for o in test[:100]])
    np.testing.assert_allclose(one_by_one, expected[:100], rtol=0, atol=1e-9)
    np.testing.assert_allclose(onnx.locate(test[0]).g, expected[0], rtol=0, atol=1e-9)
    assert isinstance(onnx.locate(make_obs(c_eih=None)), NotLocated)


def test_split_points_send_inputs_where_sklearn_sends_them():
    rng = np.random.default_rng(0)
    t = np.concatenate([rng.uniform(-800, 800, 2000), [0.0, 1e-30, -1e-30, 450.00001]])
    k = np.where(rng.random(t.size) < 0.5, 1000.0, 35.0)
    v = split_points(t, k)
    assert np.all((v * k).astype(np.float32) <= t)  # v goes left
    assert np.all((np.nextafter(v, np.inf) * k).astype(np.float32) > t)  # the next one right
    # the threshold merely converted to metres (t / k) would send some of them the other way
    assert np.any(v > t / k) and np.any(np.nextafter(v, np.inf) <= t / k)


@pytest.mark.parametrize("name", ["dt", "gb"])  # gb's trees become one grid tree per axis
def test_trees_agree_with_sklearn_at_their_splits(tmp_path, name):
    """Inputs exactly at the splits and one float64 beyond them, where a split rounded the
    other way would pick the neighbouring leaf."""
    train, g = dataset(60, 0)
    learner = LearnedLocaliser(name).fit(train, g)
    onnx = OnnxLearner(save_learner(learner, tmp_path))
    base = train[0]
    test = []
    for a, model in enumerate(learner.models):
        for tree in [model.tree_] if name == "dt" else [t.tree_ for t in model.estimators_[:, 0]]:
            inner = tree.children_left != -1
            for f, t in zip(tree.feature[inner], tree.threshold[inner], strict=True):
                v = split_points(np.array([t]), np.array([1000.0]))[0]
                for x in (v, np.nextafter(v, np.inf)):
                    c = {"fix": np.array(base.c_fix, float), "eih": np.array(base.c_eih, float)}
                    c[("fix", "eih")[f]][a] = x
                    test.append(Observation(c["fix"], c["eih"], base.T_base_fix, base.T_base_eih))
    np.testing.assert_allclose(onnx.predict(test), learner.predict(test), rtol=0, atol=1e-9)


def test_boosting_stopped_early_and_negative_stacking_weights(tmp_path):
    """AdaBoost members padded to the longest axis; a stacking weight < 0 reverses the order of
    its members' predictions, so it is applied after the median, not folded into it."""
    from sklearn.ensemble import AdaBoostRegressor, StackingRegressor
    from sklearn.linear_model import LinearRegression
    from sklearn.tree import DecisionTreeRegressor

    train, g = dataset(60, 0)
    test = random_observations(train, 200, 2)
    learner = LearnedLocaliser("sr")
    X = axis_features(np.array([o.c_fix for o in train]), np.array([o.c_eih for o in train]))
    learner.models = [
        StackingRegressor(
            [
                ("ada", AdaBoostRegressor(LinearRegression(), n_estimators=n, random_state=0)),
                ("dt", DecisionTreeRegressor(max_depth=4, random_state=0)),
            ],
            final_estimator=LinearRegression(),
        ).fit(Xa, g[:, a] * 1000)
        for a, (Xa, n) in enumerate(zip(X, (20, 7, 13), strict=True))
    ]
    learner.models[1].final_estimator_.coef_ = np.array([-0.5, 1.5])
    assert len({len(m.estimators_[0].estimators_) for m in learner.models}) > 1
    onnx = OnnxLearner(save_learner(learner, tmp_path))
    np.testing.assert_allclose(onnx.predict(test), learner.predict(test), rtol=0, atol=1e-9)


def test_one_learner_serves_several_threads(tmp_path):
    import threading

    train, g = dataset(60, 0)
    test = random_observations(train, 50, 3)
    learner = LearnedLocaliser("gb").fit(train, g)
    onnx = OnnxLearner(save_learner(learner, tmp_path))
    expected = learner.predict(test)
    wrong = []

    def worker(offset):
        for k in range(400):
            i = (k + offset) % len(test)
            if not np.allclose(onnx.predict([test[i]])[0], expected[i], rtol=0, atol=1e-9):
                wrong.append(i)

    threads = [threading.Thread(target=worker, args=(j * 7,)) for j in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not wrong


def test_models_saved_before_the_graphs_took_metres_still_predict(tmp_path):
    """The previous format: skl2onnx's graphs, one float32 input (mm) per axis model."""
    import json

    from onnx import compose
    from skl2onnx import to_onnx

    train, g = dataset(60, 0)
    test = random_observations(train, 50, 4)
    for name, n_features in (("lr", 2), ("learned_full", 12)):
        learner = LearnedLocaliser(name).fit(train, g)
        graphs = [
            compose.add_prefix(
                to_onnx(m, np.zeros((1, n_features), dtype=np.float32), target_opset=17),
                f"axis{i}_",
            )
            for i, m in enumerate(learner.models)
        ]
        merged = graphs[0]
        for graph in graphs[1:]:
            merged = compose.merge_models(merged, graph, io_map=[])
        folder = tmp_path / name
        folder.mkdir()
        (folder / "model.onnx").write_bytes(merged.SerializeToString())
        meta = {"method": name, "seed": 0, "onnx": ["model.onnx"]}
        (folder / "meta.json").write_text(json.dumps(meta))
        np.testing.assert_allclose(
            OnnxLearner(folder).predict(test), learner.predict(test), atol=5e-5
        )


def test_unfitted_learners_are_not_saved(tmp_path):
    with pytest.raises(ValueError, match="not fitted"):
        save_learner(LearnedLocaliser("lr"), tmp_path)


def test_a_save_that_fails_half_way_leaves_the_saved_learner_as_it_was(tmp_path, monkeypatch):
    import localisation.onnx.graphs as graphs

    obs, g_true = dataset(60, 1)
    first = save_learner(LearnedLocaliser("lr", seed=1).fit(obs, g_true), tmp_path)
    before = {p.name: p.read_bytes() for p in first.iterdir()}

    def broken(*_):
        raise RuntimeError("disk full")

    monkeypatch.setattr(graphs, "learner_model", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        save_learner(LearnedLocaliser("lr", seed=2).fit(obs, g_true), tmp_path)
    assert {p.name: p.read_bytes() for p in first.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["lr"]  # no half-written folder beside it
    monkeypatch.undo()
    again = save_learner(LearnedLocaliser("lr", seed=3).fit(obs, g_true), tmp_path)
    assert again == first and load_learner(again).seed == 3
    assert [p.name for p in tmp_path.iterdir()] == ["lr"]


def test_shipped_learners_load_and_predict():
    from localisation.onnx.serving import SHIPPED_LEARNERS
    from localisation.registry import load_localisers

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
