"""The rig on a machine without a display: ``pickpoint sim`` started by itself renders with
EGL, and a rig whose camera process cannot start fails at start with the cause (it never
says it is ready, which would leave every frame request to time out).

Each rig here runs on a loopback address of its own (127.0.0.9x), never meeting another
test's rig.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from robot.sim.client import RigChannel, RigUnavailable
from robot.sim.process import sim_rig


def _headless_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    env.pop("WAYLAND_DISPLAY", None)
    return {**env, **extra}


def _wait_for_hello(channel: RigChannel, proc: subprocess.Popen, timeout: float) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, f"pickpoint sim exited with code {proc.returncode}"
        try:
            return channel.hello()
        except RigUnavailable:
            time.sleep(0.3)
    pytest.fail(f"pickpoint sim did not answer within {timeout:.0f} s")


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_sim_by_itself_without_a_display_serves_camera_frames(tmp_path):
    host, port = "127.0.0.91", 1391
    log_path = tmp_path / "sim.log"
    with open(log_path, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "sim", "--host", host, "--port", str(port)],
            env=_headless_env(),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    channel = RigChannel(host, port, timeout=20)
    try:
        _wait_for_hello(channel, proc, 120)
        header, color, depth, _ = channel.frame("fixed", timeout=10.0)
        assert header["seq"] >= 1
        assert color.shape == (480, 640, 3) and color.std() > 5  # an image, not a blank
        assert (depth > 0).mean() > 0.3
        assert channel.status()["cameras_alive"] is True
    finally:
        channel.close()
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    log = log_path.read_text()
    assert "rendering with EGL" in log and "rig ready" in log, log[-2000:]


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_a_rig_whose_cameras_cannot_start_fails_at_start_saying_why(tmp_path, monkeypatch):
    # GLFW without a display: MuJoCo imports, the camera process cannot make a context
    for k, v in _headless_env(MUJOCO_GL="glfw").items():
        monkeypatch.setenv(k, v)
    for k in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(k, raising=False)
    log_path = tmp_path / "rig.log"
    started = time.monotonic()
    with (
        pytest.raises(RuntimeError, match="camera process failed to start") as failure,
        sim_rig("default", host="127.0.0.92", port=1392, log_file=log_path),
    ):
        pytest.fail("the rig said it was ready without cameras")
    message = str(failure.value)
    assert "exited with code 1 while starting" in message
    assert "MUJOCO_GL='glfw'" in message and "OpenGL" in message, message
    assert time.monotonic() - started < 90  # at once, not after the start timeout
    log = log_path.read_text()
    assert "rig ready" not in log, log[-2000:]
    last = log.strip().splitlines()[-1]
    assert last.startswith("pickpoint sim: the camera process failed to start"), log[-2000:]
