"""A real cell needs neither MuJoCo nor franky-sim: the service, started with ``RIG=real`` in a
Python that refuses to import them, gets as far as the missing hardware and stops with the
hardware's error."""

from __future__ import annotations

import errno
import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from robot.calibration.record import CalibrationRecord
from robot.cameras import FixedMount
from robot.cameras.base import CameraError
from robot.cameras.realsense import RealSenseCamera

SIM_ONLY = ("mujoco", "franky_sim")
NO_ROBOT = "127.0.0.213"  # a loopback address of no rig: every rig under test has its own
FRANKA_COMMAND_PORT = 1337  # libfranka's, fixed

REFUSE = textwrap.dedent(
    f"""
    import sys

    class RefuseSimulator:
        \"\"\"What a venv without the ``sim`` extra does on ``import mujoco``.\"\"\"

        def find_spec(self, name, path=None, target=None):
            if name.partition(".")[0] in {SIM_ONLY!r}:
                raise ModuleNotFoundError(f"No module named {{name!r}} (refused: no sim extra)")
            return None

    sys.meta_path.insert(0, RefuseSimulator())
    """
)


@pytest.fixture
def no_sim_env(tmp_path) -> dict[str, str]:
    """The environment of a Python whose ``sitecustomize`` refuses the simulator's packages."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(REFUSE)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PICKPOINT_")}
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _python(env: dict[str, str], code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_the_real_cells_modules_import_without_the_simulator(no_sim_env, tmp_path):
    code = textwrap.dedent(
        f"""
        import json, sys
        import sitecustomize
        try:
            import mujoco
            refused = False
        except ImportError:
            refused = True
        import app.service.main, app.service.open_cell, robot.cell, robot.kinematics, robot.visual
        import robot.arm.franky, robot.gripper.franky, robot.cameras.realsense
        from robot.kinematics import FR3Kinematics, Q_HOME
        FR3Kinematics().fk(Q_HOME)
        n = len(robot.visual.fr3_link_meshes())
        print(json.dumps({{"guard": sitecustomize.__file__, "refused": refused, "links": n,
                          "loaded": [m for m in {SIM_ONLY!r} if m in sys.modules]}}))
        """
    )
    r = _python(no_sim_env, code, tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    # the guard is ours (no sitecustomize of the venv's shadows it) and it works
    assert out["guard"] == str(tmp_path / "site" / "sitecustomize.py")
    assert out["refused"]
    assert out["links"] == 11
    assert out["loaded"] == []


def _nothing_listens(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex((host, port)) == errno.ECONNREFUSED


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_serve_on_a_real_cell_without_the_simulator_stops_at_the_missing_robot(
    no_sim_env, tmp_path
):
    if not _nothing_listens(NO_ROBOT, FRANKA_COMMAND_PORT):
        pytest.skip(f"something listens on {NO_ROBOT}:{FRANKA_COMMAND_PORT}: no absent robot")
    calibration = tmp_path / "calibration"
    CalibrationRecord("fixed", np.eye(4), "test", {}).save(calibration / "fixed.json")
    CalibrationRecord("eye_in_hand", np.eye(4), "test", {}).save(calibration / "eih.json")
    env = no_sim_env | {
        "PICKPOINT_ROBOT_IP": NO_ROBOT,
        "PICKPOINT_REALSENSE_FIXED_SERIAL": "000000000001",
        "PICKPOINT_REALSENSE_EIH_SERIAL": "000000000002",
        "PICKPOINT_CALIBRATION_DIR": str(calibration),
        "PICKPOINT_RECORDINGS_DIR": str(tmp_path / "recordings"),
    }
    with socket.socket() as s:  # a free port for the service
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    pickpoint = Path(sys.executable).with_name("pickpoint")
    r = subprocess.run(
        [str(pickpoint), "serve", "--rig", "real", "--port", str(port)],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=180,
    )
    log = r.stdout + r.stderr
    assert r.returncode != 0, log
    assert f"cannot connect to the FR3 at {NO_ROBOT}" in log, log
    assert "Connection to FCI refused" in log, log  # libfranka's own words: franky was reached
    assert not any(f"No module named '{m}'" in log for m in SIM_ONLY), log


def test_the_simulated_rig_without_its_extra_says_what_to_install(no_sim_env, tmp_path):
    pickpoint = Path(sys.executable).with_name("pickpoint")
    r = subprocess.run(
        [str(pickpoint), "sim", "--host", NO_ROBOT],
        env=no_sim_env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stdout + r.stderr
    assert "needs the 'sim' extra (mujoco, franky_sim not installed)" in r.stdout, r.stdout
    assert "pip install -e '.[sim]'" in r.stdout


def test_a_realsense_sdk_that_cannot_load_its_library_says_so(tmp_path, monkeypatch):
    """pyrealsense2 installed without libusb (seen on a fresh real-cell install): the error
    is the loader's, not "not installed"."""
    fake = tmp_path / "pyrealsense2"
    fake.mkdir()
    (fake / "__init__.py").write_text(
        'raise ImportError("libusb-1.0.so.0: cannot open shared object file")\n'
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "pyrealsense2", raising=False)
    camera = RealSenseCamera("fixed", mount=FixedMount(np.eye(4)), serial="000000000001")
    with pytest.raises(CameraError, match=r"installed but does not load \(libusb-1\.0\.so\.0"):
        camera.connect()
