"""Calibration on the real rig process, through the CLI, checked against the simulator's truth.

Fewer poses than the defaults to keep the suite short; the issue's targets must hold anyway."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from localisation import geometry as g
from robot.arm.franky import FrankyArm
from robot.calibration.board import BoardNotFound
from robot.calibration.record import load_calibration, load_record
from robot.calibration.routine import locate_board
from robot.cell import Cell
from robot.safety.keepout import KeepOut, KeepOutError
from robot.sim.client import Mocap
from tests.fixtures.rig import TEST_RIG_HOST, TEST_RIG_PORT

RIG = ["--host", TEST_RIG_HOST, "--port", str(TEST_RIG_PORT)]


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_calibrate_both_cameras_to_the_issue_targets(rig, tmp_path, capsys):
    eih_file, fix_file = tmp_path / "cal" / "eih.json", tmp_path / "cal" / "fixed.json"
    assert main(["calibrate", "eye-in-hand", "--poses", "10", "--out", str(eih_file), *RIG]) == 0
    out = capsys.readouterr().out
    assert "T_flange_eih by" in out and "daniilidis" in out

    eih = load_record(eih_file)
    T_fix_true, T_eih_true = Mocap(rig.channel).true_extrinsics()
    assert len(eih.poses) >= 8 and set(eih.details["methods"]) == {
        "tsai",
        "park",
        "horaud",
        "andreff",
        "daniilidis",
    }
    rot = np.degrees(g.rotation_error(eih.T[:3, :3], T_eih_true[:3, :3]))
    trans = np.linalg.norm(eih.T[:3, 3] - T_eih_true[:3, 3]) * 1e3
    assert rot <= 0.1 and trans <= 1.0, (rot, trans)

    args = ["calibrate", "fixed", "--placements", "3", "--views", "3", "--eih", str(eih_file)]
    assert main([*args, "--out", str(fix_file), *RIG]) == 0
    fixed = load_record(fix_file)
    rot = np.degrees(g.rotation_error(fixed.T[:3, :3], T_fix_true[:3, :3]))
    trans = np.linalg.norm(fixed.T[:3, 3] - T_fix_true[:3, 3]) * 1e3
    assert rot <= 0.2 and trans <= 2.0, (rot, trans)
    assert fixed.residuals["placements"] == 3 and fixed.residuals["reprojection_px_rms"] < 0.5
    assert json.loads(fix_file.read_text())["details"]["eye_in_hand"] == str(eih_file)

    # the cell starts from the newest files, and says so
    cal = load_calibration(eih_file.parent, rig.nominal_calibration())
    assert np.array_equal(cal.T_base_fix, fixed.T) and "fixed.json" in cal.source


def test_fixed_without_eye_in_hand_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no calibration/ folder here
    assert main(["calibrate", "fixed", "--out", "x.json", *RIG]) == 2
    assert "run `pickpoint calibrate eye-in-hand` first" in capsys.readouterr().out
    assert not (tmp_path / "x.json").exists()


def test_too_few_poses_refused(capsys):
    assert main(["calibrate", "eye-in-hand", "--poses", "2", "--out", "x.json", *RIG]) == 2
    assert "at least 3" in capsys.readouterr().out


def test_board_out_of_view_is_a_clear_error(rig):
    rig.channel.place_board(None)
    with Cell.simulated(rig) as cell, pytest.raises(BoardNotFound, match="board not found"):
        locate_board(cell.arm, cell.cameras["eih"], cell.kinematics, np.eye(4))


def test_calibration_moves_pass_the_guard(rig, tmp_path, monkeypatch, capsys):
    """The first move (to view the board) goes through the guard: refused there, it is never
    commanded and the calibration ends saying why."""
    commanded = []
    real_move = FrankyArm.move_joints

    def refuse(self, q0, q1):
        raise KeepOutError("the view crosses a keep-out zone (test)")

    def move(self, q, **kw):
        commanded.append(np.array(q))
        return real_move(self, q, **kw)

    monkeypatch.setattr(KeepOut, "check_joint_path", refuse)
    monkeypatch.setattr(FrankyArm, "move_joints", move)
    out = tmp_path / "eih.json"
    assert main(["calibrate", "eye-in-hand", "--poses", "10", "--out", str(out), *RIG]) == 2
    assert "keep-out zone (test)" in capsys.readouterr().out
    assert commanded == [] and not out.exists()
