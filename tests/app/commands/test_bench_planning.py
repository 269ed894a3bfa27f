"""``pickpoint bench planning`` on the default cell: its problems are what they claim (the
straight move blocked where it should be), its figures are there, and the checker is pluggable."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from app.commands.bench import planning
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.planning.validity import SphereValidity


@pytest.fixture(scope="module")
def cell():
    kin = FR3Kinematics()
    return kin, *planning.cell_problems("default", kin)


def test_the_problems_block_the_straight_move_but_not_the_start_or_the_goal(cell):
    kin, keepout, problems = cell
    kinds = {p.name.split()[-1] for p in problems}
    assert kinds == {"clear", "blocked", "narrow"} and len(problems) >= 15
    for p in problems:
        v = SphereValidity(kin, keepout, p.centres, p.radii)
        assert v.config_free(Q_HOME) and v.config_free(p.goal), p.name
        assert v.segment_free(Q_HOME, p.goal) == p.name.endswith("clear"), p.name
        robot = planning.CHECKERS["robot"](kin, keepout, p.centres, p.radii)  # each solvable
        assert robot.config_free(Q_HOME) and robot.config_free(p.goal), p.name
    narrow = [p for p in problems if p.name.endswith("narrow")]
    # the ring, a gap, and a few left out where they would touch the whole arm at either end
    assert all(len(p.centres) >= 5 for p in narrow)


def test_the_benchmark_reports_per_problem_times_and_check_rates(tmp_path, capsys):
    out, png = tmp_path / "planning.json", tmp_path / "planning.png"
    assert main(["bench", "planning", "-n", "2", "--json", str(out), "--plot", str(png)]) == 0
    result = json.loads(out.read_text())
    assert result["benchmark"] == "planning" and result["checker"] == "spheres"
    rows = result["problems"]
    for r in rows:
        assert r["success"] + sum(r["failures"].values()) == 2
        assert r["straight_free"] == r["problem"].endswith("clear")
        if r["success"]:
            assert 0 < r["p50_ms"] <= r["p95_ms"] <= r["max_ms"]
    blocked = [r for r in rows if r["problem"].endswith("blocked") and r["success"]]
    assert blocked and all(r["waypoints_median"] >= 3 for r in blocked)
    assert result["overall"]["validity_calls_per_s"] > 0
    assert result["overall"]["configs_per_s"] > result["overall"]["validity_calls_per_s"]
    assert png.stat().st_size > 10_000
    assert "target" in capsys.readouterr().out


def test_another_checker_plugs_in(monkeypatch, cell):
    _, keepout, problems = cell
    seen = []

    class Everywhere:
        def config_free(self, q: np.ndarray) -> bool:
            seen.append(q)
            return True

        def segment_free(self, q0: np.ndarray, q1: np.ndarray) -> bool:
            return True

    monkeypatch.setitem(planning.CHECKERS, "nothing", lambda *args: Everywhere())
    monkeypatch.setattr(planning, "cell_problems", lambda *a: (keepout, problems[:2]))
    args = type("Args", (), {"n": 1, "scenario": None, "checker": "nothing", "plot": None})()
    args.planner, args.seed = "RRTConnect", 0
    result = planning.bench_planning(args)
    assert result["checker"] == "nothing" and seen
    assert all(r["straight_free"] and r["waypoints_median"] == 2 for r in result["problems"])


def test_the_whole_robot_checker_sees_the_problems_obstacles(cell):
    kin, keepout, problems = cell
    p = next(p for p in problems if p.name.endswith("blocked"))
    checker = planning.CHECKERS["robot"](kin, keepout, p.centres, p.radii)
    assert checker.config_free(Q_HOME) and checker.config_free(p.goal)
    assert not checker.segment_free(Q_HOME, p.goal)  # the spheres block it for the whole robot too
    empty = planning.CHECKERS["robot"](kin, keepout, np.empty((0, 3)), np.empty(0))
    assert empty.segment_free(Q_HOME, p.goal)
