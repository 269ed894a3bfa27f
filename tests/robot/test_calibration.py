"""Calibration maths: hand-eye (all five methods), the board, the fixed camera's PnP, the files.

The real-data checks read ../shared/reference/real/handeye/ and skip when it is absent."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from localisation import geometry as g
from localisation.types import Intrinsics
from robot.calibration.board import DEFAULT_BOARD, BoardNotFound, board_facing, detect_board
from robot.calibration.fixed import solve_fixed
from robot.calibration.handeye import (
    METHODS,
    CalibrationError,
    DegenerateMotion,
    solve_hand_eye,
)
from robot.calibration.record import (
    Calibration,
    CalibrationFileError,
    CalibrationRecord,
    latest_records,
    load_calibration,
    load_record,
)

INTR = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)


def _random_pose(rng, rot_deg=40.0, trans=0.3):
    axis = rng.normal(size=3)
    R = g.rotvec_to_matrix(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0, rot_deg)))
    return g.make_transform(R, rng.uniform(-trans, trans, 3))


def _synthetic(rng, n=12, noise_deg=0.0, noise_m=0.0):
    """Flange poses about a workspace point and the board poses they give for a known X."""
    X = _random_pose(rng, 30, 0.08)
    T_base_board = g.make_transform(g.rot_z(0.3), [0.5, 0.0, 0.4])
    A, B = [], []
    for _ in range(n):
        T_base_flange = g.make_transform(t=[0.3, 0.0, 0.6]) @ _random_pose(rng, 35, 0.1)
        T_cam_board = g.invert(T_base_flange @ X) @ T_base_board
        if noise_deg or noise_m:
            T_cam_board = T_cam_board @ g.make_transform(
                g.rotvec_to_matrix(rng.normal(0, np.radians(noise_deg), 3)),
                rng.normal(0, noise_m, 3),
            )
        A.append(T_base_flange)
        B.append(T_cam_board)
    return X, A, B


# ----------------------------------------------------------------------------- hand-eye


def test_regression_24871_every_method_exact(real_file):
    d = json.loads(real_file("handeye/opencv_regression_24871.json").read_text())
    A = [
        g.make_transform(np.array(R), np.array(t))
        for R, t in zip(d["R_gripper2base"], d["t_gripper2base"], strict=True)
    ]
    B = [
        g.make_transform(np.array(R), np.array(t))
        for R, t in zip(d["R_target2cam"], d["t_target2cam"], strict=True)
    ]
    X_true = np.array(d["T_cam2gripper_true"], dtype=float)
    result = solve_hand_eye(A, B)
    assert set(result.solutions) == set(METHODS)
    for name, s in result.solutions.items():
        assert np.abs(s.T_flange_cam - X_true).max() < 1e-9, name


def _tabb(real_file):
    lines = real_file("handeye/cali.txt").read_text().split("\n")
    n = int(lines[0])
    T_cam_target = []
    for line in lines[1 : 1 + n]:
        v = [float(x) for x in line.split()[1:]]
        t = np.array(v[18:21]) * 1e-3  # mm in the file, metres here
        T_cam_target.append(g.make_transform(np.array(v[9:18]).reshape(3, 3), t))
    words = real_file("handeye/robot_cali.txt").read_text().split()
    T_hand_base = np.array([float(x) for x in words[1:]]).reshape(int(words[0]), 4, 4)
    T_hand_base[:, :3, 3] *= 1e-3
    ref = real_file("handeye/rwhe_AA_RPI_transformations.txt").read_text().split()
    i = ref.index("Z")
    Z = np.array([float(x) for x in ref[i + 2 : i + 18]]).reshape(4, 4)  # T_cam_hand, "Z 0"
    return [np.linalg.inv(T) for T in T_hand_base], T_cam_target, np.linalg.inv(Z)


def test_tabb_real_data_rotation_within_1deg(real_file):
    """A X = Z B with B base-to-hand and Z hand-to-camera: our X (T_flange_cam) is Z⁻¹. The
    set rotates little, so only the rotation is held to the reference (translation is weak).
    In millimetres Daniilidis' dual-quaternion solution is 27° off: SI units matter here."""
    T_base_hand, T_cam_target, X_ref = _tabb(real_file)
    assert len(T_base_hand) == len(T_cam_target) == 88
    result = solve_hand_eye(T_base_hand, T_cam_target)
    for name, s in result.solutions.items():
        err = np.degrees(g.rotation_error(s.T_flange_cam[:3, :3], X_ref[:3, :3]))
        assert err < 1.0, f"{name}: {err:.3f}°"


def test_synthetic_exact_and_noisy():
    rng = np.random.default_rng(1)
    X, A, B = _synthetic(rng)
    result = solve_hand_eye(A, B)
    for name, s in result.solutions.items():
        assert np.abs(s.T_flange_cam - X).max() < 1e-8, name
        assert s.residuals.translation_mm_rms < 1e-5
    X, A, B = _synthetic(rng, n=20, noise_deg=0.05, noise_m=0.0003)
    best = solve_hand_eye(A, B).best
    assert np.degrees(g.rotation_error(best.T_flange_cam[:3, :3], X[:3, :3])) < 0.1
    assert np.linalg.norm(best.T_flange_cam[:3, 3] - X[:3, 3]) < 1e-3
    assert 0.05 < best.residuals.translation_mm_rms < 2.0  # noise shows in the residual


def test_too_few_poses_refused():
    _, A, B = _synthetic(np.random.default_rng(2), n=2)
    with pytest.raises(CalibrationError, match="at least 3 poses"):
        solve_hand_eye(A, B)


def test_translation_only_is_degenerate():
    rng = np.random.default_rng(3)
    A = [g.make_transform(t=rng.uniform(-0.2, 0.2, 3)) for _ in range(10)]
    with pytest.raises(DegenerateMotion, match="hardly rotate"):
        solve_hand_eye(A, A)


def test_rotation_about_one_axis_is_degenerate():
    A = [g.make_transform(g.rot_z(a), [0.1 * a, 0, 0]) for a in np.linspace(0, 1, 8)]
    with pytest.raises(DegenerateMotion, match="one axis"):
        solve_hand_eye(A, A)


def test_bad_input_named():
    _, A, B = _synthetic(np.random.default_rng(4), n=5)
    with pytest.raises(CalibrationError, match="5 flange poses but 4"):
        solve_hand_eye(A, B[:4])
    bad = [T.copy() for T in A]
    bad[2][:3, :3] *= 2
    with pytest.raises(CalibrationError, match="pose 2 does not hold a rotation"):
        solve_hand_eye(bad, B)
    with pytest.raises(CalibrationError, match="unknown hand-eye method"):
        solve_hand_eye(A, B, methods=["tsai", "magic"])


# ----------------------------------------------------------------------------- the board


def _render_board(T_cam_board, size=(480, 640)):
    """The board image warped into a camera by the homography of its pose (grey surround)."""
    img = DEFAULT_BOARD.image(px_per_square=100)
    w, h = DEFAULT_BOARD.size
    px = np.array([[0, 0], [img.shape[1], 0], [img.shape[1], img.shape[0]], [0, img.shape[0]]])
    corners = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], float)
    uv = g.project(INTR, g.transform_points(T_cam_board, corners))
    H = cv2.getPerspectiveTransform((px - 0.5).astype(np.float32), uv.astype(np.float32))
    out = cv2.warpPerspective(img, H, (size[1], size[0]), borderValue=128, flags=cv2.INTER_AREA)
    return np.repeat(out[..., None], 3, axis=2)


def test_board_pose_recovered_from_an_image():
    T_base_cam = g.look_at(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.1, 1.0]))
    T_base_board = board_facing(np.array([0.03, 0.05, 0.5]), np.array([0.0, -0.1, -0.2]))
    T_cam_board = g.invert(T_base_cam) @ T_base_board
    view = detect_board(_render_board(T_cam_board), INTR)
    assert view.count == (DEFAULT_BOARD.squares_x - 1) * (DEFAULT_BOARD.squares_y - 1)
    assert view.rms_px < 0.5
    assert np.degrees(g.rotation_error(view.T_cam_board[:3, :3], T_cam_board[:3, :3])) < 0.5
    assert np.linalg.norm(view.T_cam_board[:3, 3] - T_cam_board[:3, 3]) < 0.003


def test_no_board_is_a_clear_error():
    with pytest.raises(BoardNotFound, match="board not found: 0 corners"):
        detect_board(np.full((480, 640, 3), 90, np.uint8), INTR)


# ----------------------------------------------------------------------------- fixed camera


def test_fixed_pnp_exact_on_spread_points():
    rng = np.random.default_rng(5)
    T_base_cam = g.look_at(np.array([-0.15, 0.0, 1.15]), np.array([0.5, 0.0, 0.6]))
    P = rng.uniform([0.3, -0.3, 0.4], [0.5, 0.3, 0.9], (60, 3))
    uv = g.project(INTR, g.transform_points(g.invert(T_base_cam), P))
    sol = solve_fixed(P, uv, INTR, placements=3)
    assert np.abs(sol.T_base_cam - T_base_cam).max() < 1e-8
    assert sol.rms_px < 1e-6 and sol.points == 60
    with pytest.raises(CalibrationError, match="saw 5 usable board corners"):
        solve_fixed(P[:5], uv[:5], INTR, placements=1)


# ----------------------------------------------------------------------------- files


def _record(kind="eye_in_hand", created=None, t=0.0):
    r = CalibrationRecord(kind, g.make_transform(t=[t, 0, 0]), "park", {"translation_mm_rms": 0.1})
    if created:
        r.created = created
    return r


def test_records_round_trip_and_newest_wins(tmp_path):
    _record(created="2026-01-01T00:00:00+00:00", t=0.1).save(tmp_path / "old.json")
    _record(created="2026-06-01T00:00:00+00:00", t=0.2).save(tmp_path / "new.json")
    _record("fixed", created="2026-02-01T00:00:00+00:00", t=0.3).save(tmp_path / "fix.json")
    (tmp_path / "junk.json").write_text("{not json")
    r = load_record(tmp_path / "new.json")
    assert r.kind == "eye_in_hand" and r.method == "park" and r.T[0, 3] == 0.2
    latest = latest_records(tmp_path)
    assert latest["eye_in_hand"].path.name == "new.json"
    assert latest["fixed"].path.name == "fix.json"
    nominal = Calibration(np.eye(4), np.eye(4), "nominal")
    cal = load_calibration(tmp_path, nominal)
    assert cal.T_flange_eih[0, 3] == 0.2 and cal.T_base_fix[0, 3] == 0.3
    assert "new.json" in cal.source and "fix.json" in cal.source
    only_nominal = load_calibration(tmp_path / "absent", nominal)
    assert only_nominal.T_flange_eih[0, 3] == 0 and "nominal" in only_nominal.source


def test_bad_calibration_files_named(tmp_path):
    with pytest.raises(CalibrationFileError, match="does not exist"):
        load_record(tmp_path / "none.json")
    (tmp_path / "a.json").write_text(json.dumps({"kind": "stereo"}))
    with pytest.raises(CalibrationFileError, match="not a calibration file"):
        load_record(tmp_path / "a.json")
    bad = _record().to_json()
    bad["T"] = (np.eye(4) * 2).tolist()
    (tmp_path / "b.json").write_text(json.dumps(bad))
    with pytest.raises(CalibrationFileError, match="not a rigid"):
        load_record(tmp_path / "b.json")


def test_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "cal.json"
    _record(t=0.1).save(path)
    monkeypatch.setattr(json, "dumps", lambda *a, **k: (_ for _ in ()).throw(OSError("disk")))
    with pytest.raises(OSError):
        _record(t=0.2).save(path)
    assert load_record(path).T[0, 3] == 0.1  # the old file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["cal.json"]
