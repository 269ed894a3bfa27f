"""``pickpoint results scenarios``: calibrated runs of every shipped scenario, and the table
and plot drawn from their evaluations."""

from __future__ import annotations

import json

import numpy as np

from app.cli import main
from app.commands.results import scenarios
from app.commands.results.steps import SCENARIOS, STEPS, Plan, scenario_result
from localisation.evaluation import evaluate
from localisation.observation import Observation
from tests.fixtures.observations import make_obs


def test_every_shipped_scenario_is_collected_calibrated_and_default_once(tmp_path, capsys):
    args = ["--data", str(tmp_path / "data"), "--results", str(tmp_path / "results")]
    assert main(["results", "--dry-run", *args, "table", "scenarios"]) == 0
    run = [x.removeprefix("$ pickpoint ") for x in capsys.readouterr().out.splitlines()]
    collects = [x for x in run if x.startswith("collect") and "--calibration" in x]
    for name in SCENARIOS[1:]:
        assert sum(f"--scenario {name} " in x for x in collects) == 1, name
    # the default scenario's calibrated run is the table's, the same command
    default = [x for x in collects if "--scenario" not in x and "--seed 0 " in x]
    assert len(default) == 2 and default[0] == default[1]
    assert len(STEPS["scenarios"](Plan())) == 2 * len(SCENARIOS)


def _result(rng: np.random.Generator) -> dict:
    obs, truth = [], []
    for _ in range(12):
        base = make_obs(rng, noise=0.0005)
        shift = rng.normal(0, 0.01, 3)
        moved = {k: getattr(base, k) + shift for k in ("c_fix", "c_eih", "cloud_fix", "cloud_eih")}
        poses = {}
        for k in ("T_base_fix", "T_base_eih"):
            T = base.__getattribute__(k).copy()
            T[:3, 3] += shift
            poses[k] = T
        obs.append(Observation(**moved, **poses, radius=base.radius))
        truth.append(np.array([0.55, 0.05, 0.5]) + shift)
    methods = ["shape_fit", "sphere_fit", "analytical_ray", "lr"]
    return evaluate(obs, np.array(truth), methods=methods, splits=2, n_jobs=1)


def test_the_table_and_plot_from_evaluations(tmp_path):
    plan = Plan(data=tmp_path / "data", results=tmp_path / "results", docs=tmp_path / "docs")
    rng = np.random.default_rng(0)
    for name in ("default", "ellipsoid"):
        out = scenario_result(plan, name).with_suffix(".json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(_result(rng)))
    png = scenarios.figure(plan)
    assert png == plan.docs / "scenarios.png" and 5_000 < png.stat().st_size < 200_000
    md = (plan.docs / "scenarios.md").read_text().splitlines()
    assert len(md) == 4 and md[2].startswith("| default | 12 |") and md[3].startswith("| ellipsoid")
    assert "`lr`" in md[2] and "≤ 1.0" in md[2] and "≤ 2.0" in md[3]
    assert md[2].rstrip().endswith("% |"), "shape_fit's coverage"


def test_no_results_no_figure(tmp_path):
    assert scenarios.figure(Plan(results=tmp_path, docs=tmp_path / "docs")) is None
    assert not (tmp_path / "docs").exists()
