"""Data collection end to end on the real rig process."""

import json

import numpy as np

from app.experiments.collection import collect
from localisation.dataset import load_dataset
from localisation.localisers import AnalyticalRay
from tests.fixtures.rig import TEST_RIG_HOST, TEST_RIG_PORT


def test_collect_writes_a_dataset_of_labelled_poses(rig, tmp_path):
    out = collect(tmp_path / "data", poses=2, host=TEST_RIG_HOST, port=TEST_RIG_PORT)
    obs, g, meta = load_dataset(out)
    assert len(obs) == 2 and g.shape == (2, 3)
    assert meta["n_samples"] == 2 and meta["calibration"].startswith("scenario nominal")
    assert json.loads((out / "metadata.json").read_text())["units"] == "metres, base frame"
    for o, gt in zip(obs, g, strict=True):
        # the eye-in-hand camera was brought close; both surface points lie on the fruit
        assert 0.2 < np.linalg.norm(o.c_eih - o.T_base_eih[:3, 3]) < 0.5
        assert abs(np.linalg.norm(o.c_fix - gt) - 0.035) < 0.02
        assert abs(np.linalg.norm(o.c_eih - gt) - 0.035) < 0.02
        assert np.linalg.norm(AnalyticalRay().locate(o).g - gt) < 0.02
        assert len(o.cloud("eih")) > 100
