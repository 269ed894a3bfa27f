"""Trained learners on disk and at prediction time: skops for the model, ONNX for speed.

A saved learner is a folder ``<dir>/<name>/`` holding ``model.skops`` (the fitted scikit-learn
estimators, saved without pickle), ``model.onnx`` (the three per-axis models, or
``learned_full``'s one, converted with skl2onnx and merged into one graph) and ``meta.json``
(method, training metadata, date, feature layout). :class:`OnnxLearner` predicts with
onnxruntime — tens of microseconds a sample, where scikit-learn's own ``predict`` takes
0.2–100 ms — and behaves like any other localiser.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np

from .learners import MM, LearnedLocaliser, axis_features, full_features, locate_with
from .localisers import Result
from .observation import Observation

TRUSTED_PREFIXES = ("sklearn.",)


def save_learner(learner: LearnedLocaliser, directory: Path, extra: dict | None = None) -> Path:
    """Write ``learner`` (fitted) to ``directory/<name>/``; returns that folder."""
    import skops.io as sio
    from skl2onnx import to_onnx

    if not learner.fitted:
        raise ValueError(f"learner {learner.name!r} is not fitted")
    out = Path(directory) / learner.name
    out.mkdir(parents=True, exist_ok=True)
    sio.dump(learner.models, out / "model.skops")
    from onnx import compose

    n_features = 12 if learner.name == "learned_full" else 2
    graphs = [
        compose.add_prefix(
            to_onnx(_exportable(m), np.zeros((1, n_features), dtype=np.float32), target_opset=17),
            f"axis{i}_",
        )
        for i, m in enumerate(learner.models)
    ]
    merged = graphs[0]
    for graph in graphs[1:]:  # one graph, one session run per prediction
        merged = compose.merge_models(merged, graph, io_map=[])
    (out / "model.onnx").write_bytes(merged.SerializeToString())
    files = ["model.onnx"]
    meta = {
        "method": learner.name,
        "seed": learner.seed,
        "training": learner.training,
        "onnx": files,
        "features": "learned_full: c_fix, c_eih (mm), ray_fix, ray_eih (×35)"
        if learner.name == "learned_full"
        else "per axis a: (a_fix, a_eih) in mm → a_G in mm",
        "saved": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        **(extra or {}),
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    return out


def _exportable(model):
    """The model as ONNX should compute it, exactly but cheaper or more precisely. A
    linear-kernel SVR is exported as the linear function it is (``coef_ · x + intercept_``):
    ONNX's SVMRegressor sums kernel products with the support vectors in float32, which on
    millimetre coordinates (~500) loses up to 10 mm."""
    from sklearn.ensemble import BaggingRegressor
    from sklearn.linear_model import LinearRegression
    from sklearn.svm import SVR

    def linear(coef, intercept, n) -> LinearRegression:
        lin = LinearRegression()
        lin.coef_ = np.asarray(coef, dtype=np.float64).ravel()
        lin.intercept_ = float(np.ravel(intercept)[0])
        lin.n_features_in_ = n
        return lin

    if isinstance(model, SVR) and model.kernel == "linear":
        return linear(model.coef_, model.intercept_, model.n_features_in_)
    # Bagging of linear models on every feature is the mean linear model, exactly: export that
    # instead of 100 graphs (≈ 340 µs → 20 µs a prediction).
    n = getattr(model, "n_features_in_", 0)
    if (
        isinstance(model, BaggingRegressor)
        and all(isinstance(e, LinearRegression) for e in model.estimators_)
        and all(list(f) == list(range(n)) for f in model.estimators_features_)
    ):
        coef = np.mean([e.coef_ for e in model.estimators_], axis=0)
        intercept = np.mean([e.intercept_ for e in model.estimators_])
        return linear(coef, intercept, n)
    return model


def load_learner(folder: Path) -> LearnedLocaliser:
    """The scikit-learn learner from ``model.skops`` (only scikit-learn types are trusted)."""
    import skops.io as sio

    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    path = folder / "model.skops"
    untrusted = sio.get_untrusted_types(file=path)
    bad = [t for t in untrusted if not t.startswith(TRUSTED_PREFIXES)]
    if bad:
        raise ValueError(f"{path} contains types that are not scikit-learn's: {bad[:3]}")
    learner = LearnedLocaliser(meta["method"], seed=meta.get("seed", 0))
    learner.models = sio.load(path, trusted=untrusted)
    learner.training = meta.get("training", {})
    return learner


class OnnxLearner:
    """A saved learner predicting with onnxruntime (one thread)."""

    def __init__(self, folder: Path):
        import onnxruntime as ort

        folder = Path(folder)
        self.meta = json.loads((folder / "meta.json").read_text())
        self.name = self.meta["method"]
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            str(folder / self.meta["onnx"][0]), opts, providers=["CPUExecutionProvider"]
        )
        self._inputs = [i.name for i in self.session.get_inputs()]  # one per axis model

    def predict(self, observations: list[Observation]) -> np.ndarray:
        """(N, 3) metres."""
        if self.name == "learned_full":
            X = full_features(observations).astype(np.float32)
            y = self.session.run(None, {self._inputs[0]: X})[0]
            return np.asarray(y, dtype=np.float64).reshape(-1, 3) / MM
        c_fix = np.array([o.c_fix for o in observations], dtype=np.float64)
        c_eih = np.array([o.c_eih for o in observations], dtype=np.float64)
        feed = {
            name: X.astype(np.float32)
            for name, X in zip(self._inputs, axis_features(c_fix, c_eih), strict=True)
        }
        cols = [np.asarray(y, dtype=np.float64).ravel() for y in self.session.run(None, feed)]
        return np.column_stack(cols) / MM

    def locate(self, obs: Observation) -> Result:
        return locate_with(self.name, self.predict, obs)


SHIPPED_LEARNERS = Path(__file__).resolve().parent / "models" / "learners"


class UnknownMethod(ValueError):
    """A method name that is neither a geometric localiser nor a trained learner."""


def load_localisers(names, models_dir: Path | None = None) -> dict:
    """Localisers by name: geometric ones built, learners loaded from ``models_dir/<name>/``
    (default: the shipped models, trained on the default scenario's calibrated data set)."""
    from .learners import LEARNERS
    from .localisers import GEOMETRIC

    models_dir = Path(models_dir) if models_dir is not None else SHIPPED_LEARNERS
    out = {}
    for name in names:
        if name in GEOMETRIC:
            out[name] = GEOMETRIC[name]()
        elif name in LEARNERS:
            folder = models_dir / name
            if not (folder / "meta.json").is_file():
                raise UnknownMethod(
                    f"learner {name!r} has no trained model in {models_dir} "
                    f"(train one with `pickpoint train --methods {name}`)"
                )
            out[name] = OnnxLearner(folder)
        else:
            known = ", ".join([*GEOMETRIC, *LEARNERS])
            raise UnknownMethod(f"unknown method {name!r}; methods: {known}")
    return out
