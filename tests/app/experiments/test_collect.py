"""Data collection end to end on the real rig process."""

import json

import numpy as np

from app.experiments.collection import collect
from localisation.dataset import load_dataset
from localisation.localisers import AnalyticalRay
from robot.arm.franky import FrankyArm
from robot.safety.keepout import KeepOut, KeepOutError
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


def test_every_collection_move_passes_the_guard(rig, tmp_path, monkeypatch):
    """The view moves and the parking go through GuardedArm's checks, not to the arm direct;
    a view the guard refuses is skipped as ``refused`` and nothing is commanded for it."""
    checked, commanded = [], []
    real_check = KeepOut.check_joint_path
    real_move = FrankyArm.move_joints

    def check(self, q0, q1):
        checked.append(np.array(q1))
        if len(checked) == 2:  # the first view move: refuse it as the trunk would
            raise KeepOutError("the first view crosses a keep-out zone (test)")
        return real_check(self, q0, q1)

    def move(self, q, **kw):
        commanded.append(np.array(q))
        return real_move(self, q, **kw)

    monkeypatch.setattr(KeepOut, "check_joint_path", check)
    monkeypatch.setattr(FrankyArm, "move_joints", move)
    out = collect(tmp_path / "data", poses=1, host=TEST_RIG_HOST, port=TEST_RIG_PORT)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["skipped"].get("refused") == 1
    assert len(commanded) >= 2 and len(checked) == len(commanded) + 1
    for q in commanded:  # each commanded pose was checked first
        assert any(np.array_equal(q, c) for c in checked)
    assert not any(np.array_equal(checked[1], q) for q in commanded)
