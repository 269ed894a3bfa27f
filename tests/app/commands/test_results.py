"""``pickpoint results``: the commands behind each figure, and the figures drawn from their
outputs (real evaluations and trial summaries of small synthetic runs, no rig)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from app.cli import main
from app.commands.results import figures
from app.commands.results.steps import STEPS, Plan
from app.experiments.trial import summarise
from localisation.evaluation import evaluate
from tests.fixtures.observations import dataset


def _plan(tmp: Path, **over) -> Plan:
    return Plan(data=tmp / "data", results=tmp / "results", docs=tmp / "docs", **over)


def _commands(tmp: Path, capsys, *extra: str) -> list[str]:
    args = ["--data", str(tmp / "data"), "--results", str(tmp / "results")]
    assert main(["results", "--dry-run", *args, *extra]) == 0
    return capsys.readouterr().out.splitlines()


def test_dry_run_lists_every_figure_s_commands_in_order(tmp_path, capsys):
    lines = _commands(tmp_path, capsys, "--attempts", "1", "--seeds", "0,9001")
    run = [x.removeprefix("$ pickpoint ") for x in lines if x.startswith("$ ")]
    first = {k: next(i for i, x in enumerate(run) if x.startswith(k)) for k in ("calibrate fixed",)}
    calibrated = next(i for i, x in enumerate(run) if "--calibration" in x)
    assert first["calibrate fixed"] < calibrated, "the calibrated runs need the calibration"
    trials = [x for x in run if x.startswith("trial")]
    assert len(trials) == 2 and all("--attempts 1" in x for x in trials)
    assert any("--seed 9001" in x for x in trials) and any("--seed 0 " in x for x in trials)
    assert sum(x.startswith("collect") and "--scenario" in x for x in run) == 5 * 2, "per seed"
    assert all("--host 127.0.0.61" in x for x in run if x.startswith(("collect", "trial")))
    assert not (tmp_path / "results").exists(), "a dry run runs nothing"


def test_a_run_whose_output_is_there_is_skipped(tmp_path, capsys):
    eih = tmp_path / "data" / "calibration" / "eih.json"
    eih.parent.mkdir(parents=True)
    eih.write_text("{}")
    lines = _commands(tmp_path, capsys, "calibration")
    assert lines[0].startswith("results: done already") and "eye-in-hand" in lines[0]
    assert lines[1].startswith("$ pickpoint calibrate fixed")


def test_an_unknown_step_is_refused(capsys):
    assert main(["results", "tables"]) == 2
    assert "unknown step 'tables'" in capsys.readouterr().out


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


def _trial_record(method: str, k: int, success: bool) -> dict:
    return {
        "fruit": k,
        "attempt": 1,
        "method": method,
        "success": success,
        "outcome": "picked" if success else "missed_grasp",
        "tries": ["picked"],
        "localisation_error_mm": [3.0 + k],
        "cycle_time_s": 5.0,
        "wall_time_s": 9.0,
        "timings_s": {},
        "detail": "",
        "knocked_off": [],
    }


def test_table_and_trial_figures_from_real_summaries(tmp_path):
    plan = _plan(tmp_path)
    obs, g = dataset(30, seed=1)
    for seed in plan.seeds:
        for cal in ("nominal", "calibrated"):
            r = evaluate(obs, g, methods=["lr", "analytical", "sphere_fit"], splits=2, n_jobs=1)
            _write(plan.results / f"table-s{seed}-{cal}.json", r)
        records = {
            m: [_trial_record(m, k, success=k < 3) for k in range(4)] for m in figures.TRIAL_METHODS
        }
        trial = summarise(records, 4, 1, Counter())
        _write(plan.results / f"trial-s{seed}-x3.json", {**trial, "complete": True})
    for draw, name in ((figures.table1, "table1"), (figures.trial, "trial")):
        png = draw(plan)
        assert png == plan.docs / f"{name}.png"
        assert 5_000 < png.stat().st_size < 150_000
    table = (plan.docs / "table1.md").read_text()
    assert "seed 0 (tuned on), nominal" in table and "seed 9001 (unseen), calibrated" in table
    assert "| `lr` | 4.46 |" in table, "the paper's MED beside ours"
    trial_md = (plan.docs / "trial.md").read_text()
    assert "| seed 9001 (unseen) | `adaboost` | 3/4 (75.0%) | 88.8% |" in trial_md


def test_calibration_figure_shows_every_method_against_the_truth(tmp_path):
    plan = _plan(tmp_path)
    methods = {
        m: {"truth_error": {"rotation_deg": 0.01 * (i + 1), "translation_mm": 0.1 * (i + 1)}}
        for i, m in enumerate(("tsai", "park", "horaud", "andreff", "daniilidis"))
    }
    _write(plan.calibration / "eih.json", {"method": "park", "details": {"methods": methods}})
    truth = {"rotation_deg": 0.02, "translation_mm": 0.3}
    _write(plan.calibration / "fixed.json", {"details": {"truth_error": truth}})
    assert figures.calibration(plan).stat().st_size < 150_000
    md = (plan.docs / "calibration.md").read_text()
    assert "| eih park (kept) | 0.020 | 0.20 |" in md
    assert "| fixed PnP | 0.020 | 0.30 |" in md
    assert "| fixed nominal | 0.500 | 4.00 |" in md, "the scenario's stated starting error"


def test_a_figure_without_outputs_is_skipped(tmp_path):
    plan = _plan(tmp_path)
    for name in STEPS:
        assert figures.FIGURES[name](plan) is None
    assert not plan.docs.exists()


@pytest.mark.parametrize("seeds", [(0,), (0, 9001)])
def test_detector_figure_from_bench_results(tmp_path, seeds):
    plan = _plan(tmp_path, detector_seeds=seeds)
    q = {
        "images": 10,
        "boxes": 20,
        "ap50": 0.9,
        "recall_visible": 0.95,
        "centre_error_px": {"median": 1.3, "p95": 3.9},
        "median_inference_ms": 4.2,
    }
    q["per_scenario"] = {"default": dict(q), "occluded": {**q, "ap50": 0.7}}
    for s in seeds:
        run = {"machine": "test", "shipped_model": q, "colour_baseline": {**q, "ap50": 0.5}}
        _write(plan.results / f"detector-s{s}.json", run)
    assert figures.detector(plan).stat().st_size < 150_000
    md = (plan.docs / "detector.md").read_text()
    assert "| seed 0 (held-out set), 10 | shipped | 0.900 | 0.950 | 1.30 / 3.90 | 4.2 |" in md
    assert md.count("| colour | 0.500 |") == len(seeds)


def test_an_unfinished_collection_is_not_done(tmp_path):
    collect = next(r for r in STEPS["table"](_plan(tmp_path)) if r.argv[0] == "collect")
    assert collect.folder is not None and collect.output.parent == collect.folder
    assert not collect.done()
    _write(collect.output, {"complete": False, "count": 17})
    assert not collect.done(), "a collection that stopped early is run again"
    _write(collect.output, {"complete": True})
    assert collect.done()


def test_reexpressed_seeds_score_the_calibrated_collection_as_nominal(tmp_path, capsys):
    lines = _commands(tmp_path, capsys, "table", "--reexpress", "9001")
    run = [x.removeprefix("$ pickpoint ") for x in lines if x.startswith("$ ")]
    collects = [x for x in run if x.startswith("collect")]
    assert [("--seed 9001" in x, "--calibration" in x) for x in collects] == [
        (False, False),
        (False, True),
        (True, True),
    ], "seed 9001 is collected once, calibrated"
    assert run[-1].startswith(f"evaluate --data {tmp_path}/data/default-s9001-calibrated ")
    assert "--as-calibrated nominal" in run[-1] and "table-s9001-nominal.json" in run[-1]


def test_a_run_made_by_another_results_run_while_this_one_waited_is_not_run_again(tmp_path):
    """Two ``results`` runs in one folder (a second started while the first collects): the
    second asks whether a command is done only once it holds the lock, so what the first made
    meanwhile is skipped, neither run twice nor set aside half-written."""
    import fcntl
    import io
    import threading
    from contextlib import redirect_stdout

    lock, out = tmp_path / "heavy.lock", io.StringIO()
    args = ["results", "calibration", "--lock", str(lock), "--data", str(tmp_path / "data")]
    args += ["--results", str(tmp_path / "results"), "--docs", str(tmp_path / "docs")]
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # the first run is busy with its command
        with redirect_stdout(out):
            second = threading.Thread(target=main, args=(args,), daemon=True)
            second.start()
            second.join(0.5)
            assert second.is_alive(), "it waits for the lock before deciding anything"
            calibration = tmp_path / "data" / "calibration"
            calibration.mkdir(parents=True)
            for name in ("eih.json", "fixed.json"):  # what the first run made meanwhile
                (calibration / name).write_text("{}")
            fcntl.flock(held, fcntl.LOCK_UN)
            second.join(30)
    assert not second.is_alive()
    lines = [x for x in out.getvalue().splitlines() if x.startswith(("$", "results: done"))]
    assert len(lines) == 2 and all(x.startswith("results: done already") for x in lines), lines
