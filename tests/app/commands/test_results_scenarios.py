"""``pickpoint results scenarios``: calibrated runs of every shipped scenario, and the table
and plot drawn from their evaluations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from app.cli import main
from app.commands.results import scenarios
from app.commands.results.steps import SCENARIOS, STEPS, Plan, scenario_data, scenario_result
from localisation.evaluation import evaluate
from localisation.observation import Observation
from tests.fixtures.observations import make_obs


def test_every_shipped_scenario_is_collected_calibrated_at_each_seed_default_once(tmp_path, capsys):
    args = ["--data", str(tmp_path / "data"), "--results", str(tmp_path / "results")]
    assert main(["results", "--dry-run", *args, "--seeds", "0,9001", "table", "scenarios"]) == 0
    run = [x.removeprefix("$ pickpoint ") for x in capsys.readouterr().out.splitlines()]
    collects = [x for x in run if x.startswith("collect") and "--calibration" in x]
    for seed in (0, 9001):
        for name in SCENARIOS[1:]:
            found = [x for x in collects if f"--scenario {name} " in x and f"--seed {seed} " in x]
            assert len(found) == 1, (name, seed)
            assert f"--out {tmp_path / 'data' / f'{name}-s{seed}-calibrated'}" in found[0]
        # the default scenario's calibrated run is the table's, the same command
        default = [x for x in collects if "--scenario" not in x and f"--seed {seed} " in x]
        assert len(default) == 2 and default[0] == default[1], seed
    # the tuned-on seed's scenario runs all come before the unseen seed's
    steps = STEPS["scenarios"](Plan())
    seeds = [int(r.argv[r.argv.index("--seed") + 1]) for r in steps if r.argv[0] == "collect"]
    assert seeds == [0] * len(SCENARIOS) + [9001] * len(SCENARIOS)
    assert len(steps) == 2 * 2 * len(SCENARIOS)


def test_the_tuned_on_seed_keeps_its_paths_and_every_seed_has_its_own():
    plan = Plan(seeds=(0, 9001))
    assert scenario_data(plan, "ellipsoid") == Path("data/ellipsoid-s0-calibrated")
    assert scenario_result(plan, "ellipsoid") == Path("results/scenario-ellipsoid-calibrated")
    assert scenario_result(plan, "default") == Path("results/table-s0-calibrated")
    assert scenario_result(plan, "ellipsoid", 9001) == Path(
        "results/scenario-ellipsoid-s9001-calibrated"
    )
    assert scenario_result(plan, "default", 9001) == Path("results/table-s9001-calibrated")
    outputs = [r.output for r in STEPS["scenarios"](plan)]
    assert len(set(outputs)) == len(outputs), "no two runs leave the same file"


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
    for name, seed in (("default", 0), ("ellipsoid", 0), ("ellipsoid", 9001)):
        out = scenario_result(plan, name, seed).with_suffix(".json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(_result(rng)))
    png = scenarios.figure(plan)
    assert png == plan.docs / "scenarios.png" and 5_000 < png.stat().st_size < 200_000
    md = (plan.docs / "scenarios.md").read_text().splitlines()
    tuned, unseen = (
        md.index("**seed 0 (tuned on)**"),
        md.index("**seed 9001 (unseen, never looked at)**"),
    )
    assert tuned == 0 and unseen == 7, md
    assert md[4].startswith("| default | 12 |") and md[5].startswith("| ellipsoid")
    assert "`lr`" in md[4] and "≤ 1.0" in md[4] and "≤ 2.0" in md[5]
    assert md[4].rstrip().endswith("% |"), "shape_fit's coverage"
    # the unseen seed's table holds only what was run at it
    assert len(md) == 12 and md[11].startswith("| ellipsoid | 12 |")


def test_no_results_no_figure(tmp_path):
    assert scenarios.figure(Plan(results=tmp_path, docs=tmp_path / "docs")) is None
    assert not (tmp_path / "docs").exists()
