"""The calibration-error study on made-up fruit: no error scores as evaluate does, a known error
moves a geometric method's G by about what it moves the points, the learners can learn a
constant error away, the tolerance reads the sweep, and the command refuses what it cannot use."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.cli import main
from app.experiments import calibration_error as ce
from localisation import geometry as g
from localisation.dataset import DatasetWriter, Sample, with_extrinsics
from localisation.evaluation import evaluate
from localisation.observation import Observation
from tests.fixtures.observations import R, make_obs

T_FLANGE_EIH = g.make_transform(g.rot_z(0.3), np.array([0.05, 0.0, 0.04]))


def observations(n: int = 20, seed: int = 0) -> tuple[list[Observation], np.ndarray, dict]:
    """Fruit around the cell's reach, each seen by both cameras (noisy clouds), with the
    metadata a calibrated data set has."""
    rng = np.random.default_rng(seed)
    obs, centres = [], []
    for _ in range(n):
        c = np.array([0.55, 0.0, 0.5]) + rng.uniform(-0.08, 0.08, 3)
        obs.append(make_obs(rng, 0.0005, centre=c))
        centres.append(c)
    meta = {
        "scenario": "made-up",
        # one fixed-camera pose for the whole set (the first fruit's), as a real cell has
        "T_base_fix_calibration": obs[0].T_base_fix.tolist(),
        "T_flange_eih_calibration": T_FLANGE_EIH.tolist(),
    }
    return obs, np.array(centres), meta


def test_an_error_of_zero_changes_nothing():
    obs, _, meta = observations(3)
    same = ce.miscalibrated(obs, meta, ce.Level(0.0, 0.0), np.random.default_rng(0))
    for a, b in zip(obs, same, strict=True):
        assert np.allclose(a.cloud_fix, b.cloud_fix, atol=1e-12)
        assert np.allclose(a.T_base_eih, b.T_base_eih, atol=1e-12)


def test_the_error_transform_has_the_size_asked_for():
    T = ce.error_transform(0.5, 3.0, np.random.default_rng(4))
    assert math.degrees(g.rotation_angle(T[:3, :3])) == pytest.approx(0.5)
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(0.003)


def test_no_error_scores_as_evaluate_and_a_shift_moves_the_fit_by_about_as_much():
    obs, centres, meta = observations()
    sweep = [ce.Level(0.0, 0.0), ce.Level(0.0, 5.0)]
    result = ce.sensitivity(obs, centres, meta, methods=["sphere_fit"], sweep=sweep, draws=2)
    direct = evaluate(obs, centres, methods=["sphere_fit"], splits=5)
    calibrated, shifted = result["levels"]
    assert calibrated["med_mm"]["sphere_fit"] == [direct["methods"]["sphere_fit"]["med_mm"]]
    assert calibrated["med_mm"]["sphere_fit"][0] < 1.0
    # each camera's points move 5 mm (the arm camera's by its hand-eye error): the fit of both
    # clouds lands between them, 2.5–5 mm off
    assert len(shifted["med_mm"]["sphere_fit"]) == 2
    assert all(1.5 < m < 6.0 for m in shifted["med_mm"]["sphere_fit"]), shifted


def test_a_constant_error_is_learnt_away_by_a_learner_not_by_the_geometry():
    obs, centres, meta = observations(40)
    fix = np.asarray(meta["T_base_fix_calibration"])
    moved = g.make_transform(None, np.array([0.02, 0.0, 0.0]))  # the fixed camera 20 mm off
    wrong = [with_extrinsics(o, fix, fix @ moved, T_FLANGE_EIH, T_FLANGE_EIH) for o in obs]
    r = evaluate(wrong, centres, methods=["sphere_fit", "lr"], splits=5)["methods"]
    assert r["sphere_fit"]["med_mm"] > 2.0
    assert r["lr"]["med_mm"] < r["sphere_fit"]["med_mm"] / 2


def test_the_tolerance_is_the_largest_error_before_the_first_that_misses():
    result = {
        "levels": [
            {"rotation_deg": 0.0, "translation_mm": 0.0, "med_mm": {"m": [0.5]}},
            {"rotation_deg": 0.1, "translation_mm": 0.0, "med_mm": {"m": [1.0, 1.9]}},
            {"rotation_deg": 0.5, "translation_mm": 0.0, "med_mm": {"m": [1.5, 2.1]}},
            {"rotation_deg": 1.0, "translation_mm": 0.0, "med_mm": {"m": [1.8, 1.9]}},
            {"rotation_deg": 0.0, "translation_mm": 2.0, "med_mm": {"m": [2.5, 2.6]}},
        ]
    }
    assert ce.tolerance(result, "m", "rotation", 2.0) == 0.1  # its worst draw at 0.5° misses
    assert ce.tolerance(result, "m", "translation", 2.0) == 0.0
    assert ce.tolerance(result, "m", "rotation", 0.4) is None


def save_dataset(folder, obs, centres, meta) -> None:
    w = DatasetWriter(folder, meta)
    for o, c in zip(obs, centres, strict=True):
        w.add(Sample(o, c, 0, (0.9, 0.9), (1.0, 0.4), R))
    w.close()


def test_the_command_writes_its_table_and_plot_and_refuses_an_uncalibrated_set(tmp_path, capsys):
    obs, centres, meta = observations(12)
    data = tmp_path / "data"
    save_dataset(data, obs, centres, meta)
    out = tmp_path / "ce.json"
    args = ["calibration-error", "--data", str(data), "--json", str(out), "--methods", "sphere_fit"]
    args += ["--rotations-deg", "0.5", "--translations-mm", "", "--draws", "1", "--splits", "2"]
    assert main([*args, "--report", str(tmp_path / "ce.md")]) == 0
    saved = json.loads(out.read_text())
    assert [(lv["rotation_deg"], lv["translation_mm"]) for lv in saved["levels"]] == [
        (0.0, 0.0),
        (0.5, 0.0),
    ]
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert "| 0.5° |" in (tmp_path / "ce.md").read_text()
    bare = tmp_path / "bare"
    save_dataset(bare, obs, centres, {"scenario": "made-up"})
    capsys.readouterr()
    assert main(["calibration-error", "--data", str(bare), "--json", str(out)]) == 2
    assert "collect it with --calibration" in capsys.readouterr().out
