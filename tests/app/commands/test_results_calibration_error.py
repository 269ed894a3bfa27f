"""``pickpoint results calibration-error``: its runs (the table's tuned-on calibrated
collection, then the sweep over it) and its figure from the sweep's JSON."""

from __future__ import annotations

import json
from pathlib import Path

from app.cli import main
from app.commands.results import calibration_error
from app.commands.results.steps import STEPS, Plan


def _plan(tmp: Path) -> Plan:
    return Plan(data=tmp / "data", results=tmp / "results", docs=tmp / "docs")


def test_it_sweeps_the_tables_calibrated_collection_at_the_tuned_on_seed(tmp_path, capsys):
    runs = STEPS["calibration-error"](_plan(tmp_path))
    collect, sweep = runs
    assert collect.argv[0] == "collect" and "--calibration" in collect.argv
    assert collect.output == tmp_path / "data" / "default-s0-calibrated" / "metadata.json"
    assert sweep.argv[:3] == ("calibration-error", "--data", str(collect.output.parent))
    args = ["--data", str(tmp_path / "data"), "--results", str(tmp_path / "results")]
    assert main(["results", "calibration-error", "--dry-run", *args]) == 0
    assert "$ pickpoint calibration-error --data" in capsys.readouterr().out


def test_the_figure_and_table_come_from_the_sweeps_json(tmp_path):
    plan = _plan(tmp_path)
    levels = [
        {"rotation_deg": 0.0, "translation_mm": 0.0, "med_mm": {"shape_fit": [0.5], "lr": [3.6]}},
        {
            "rotation_deg": 0.5,
            "translation_mm": 0.0,
            "med_mm": {"shape_fit": [3.0, 4.0], "lr": [4.0, 4.1]},
        },
        {
            "rotation_deg": 0.0,
            "translation_mm": 2.0,
            "med_mm": {"shape_fit": [1.5, 1.9], "lr": [3.6, 3.7]},
        },
    ]
    result = {"n_samples": 48, "draws": 2, "splits": 5, "scenario": "default", "levels": levels}
    plan.results.mkdir(parents=True)
    (plan.results / "calibration-error.json").write_text(json.dumps(result))
    png = calibration_error.figure(plan)
    assert png == plan.docs / "calibration_error.png" and png.stat().st_size > 10_000
    md = (plan.docs / "calibration_error.md").read_text()
    assert "| 0.5° | 3.50 (4.00) | 4.05 (4.10) |" in md
    assert "| ≤ 2 mm up to (rotation) | < 0.5° | – |" in md
    assert "| ≤ 2 mm up to (translation) | 2 mm | – |" in md
