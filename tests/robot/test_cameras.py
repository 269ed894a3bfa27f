"""The camera interface, the mounts, the backend factory and the RealSense backend.

pyrealsense2 (the ``realsense`` extra) is not needed: the missing-SDK error is checked when it
is absent, and the backend's logic runs against a small stand-in module that imitates the parts
of the pyrealsense2 API it uses (pipeline, config, align, frames, playback).
"""

import dataclasses
import importlib.util
import sys
import time
import types

import numpy as np
import pytest

from localisation import geometry as g
from localisation.types import Intrinsics, RGBDFrame
from robot.cameras import (
    CAMERA_KINDS,
    Camera,
    CameraConfig,
    CameraEndOfStream,
    CameraError,
    CameraNotConnected,
    CameraTimeout,
    EyeInHandMount,
    FixedMount,
    RealSenseCameraConfig,
    SimCameraConfig,
    make_camera,
)
from robot.cameras.base import CameraBase
from robot.cameras.realsense import RealSenseCamera
from robot.kinematics import Q_HOME, FR3Kinematics

T_FIX = g.make_transform(g.rot_y(-np.pi / 3), [1.2, 0.1, 0.8])
T_FLANGE_CAM = g.make_transform(g.rot_z(np.pi / 2), [0.05, 0.0, 0.04])


# ----------------------------------------------------------------------------- mounts


def test_fixed_mount_returns_a_copy_of_the_calibration():
    T = T_FIX.copy()
    mount = FixedMount(T)
    T[0, 3] = 99.0  # later changes to the caller's array do not leak in
    pose = mount.pose()
    assert np.array_equal(pose, T_FIX) and pose.dtype == np.float64
    pose[1, 3] = 42.0
    assert np.array_equal(mount.pose(), T_FIX)


def test_mounts_refuse_non_rigid_transforms():
    with pytest.raises(ValueError, match="rigid"):
        FixedMount(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="4×4"):
        FixedMount(np.eye(3))
    with pytest.raises(ValueError, match="T_flange_cam"):
        EyeInHandMount(lambda: Q_HOME, FR3Kinematics(), np.zeros((4, 4)))


def test_eye_in_hand_mount_follows_the_arm():
    kin = FR3Kinematics()
    q = {"now": Q_HOME.copy()}
    mount = EyeInHandMount(lambda: q["now"], kin, T_FLANGE_CAM)
    assert np.allclose(mount.pose(), kin.fk(Q_HOME, "flange") @ T_FLANGE_CAM, atol=1e-12)
    q["now"] = Q_HOME + np.array([0.3, -0.2, 0.1, 0.2, -0.4, 0.3, 0.5])
    expected = kin.fk(q["now"], "flange") @ T_FLANGE_CAM
    assert np.allclose(mount.pose(), expected, atol=1e-12)
    assert g.is_rigid(mount.pose())
    assert np.array_equal(mount.T_flange_cam, T_FLANGE_CAM)


# ----------------------------------------------------------------------------- factory


def test_make_camera_rejects_a_config_of_no_backend_listing_the_valid_ones():
    @dataclasses.dataclass(frozen=True)
    class Nonsense(CameraConfig):
        pass

    with pytest.raises(ValueError, match="Nonsense") as info:
        make_camera(Nonsense("fixed"), FixedMount(T_FIX))
    for kind in CAMERA_KINDS:
        assert kind.__name__ in str(info.value)
    assert set(CAMERA_KINDS) == {SimCameraConfig, RealSenseCameraConfig}


def test_camera_configs_are_checked_when_made():
    with pytest.raises(ValueError, match="width"):
        RealSenseCameraConfig("fixed", width=0)
    with pytest.raises(ValueError, match="warmup_frames"):
        RealSenseCameraConfig("fixed", warmup_frames=-1)
    with pytest.raises(ValueError, match="not both"):
        RealSenseCameraConfig("fixed", serial="1", bag="x.bag")
    with pytest.raises(ValueError, match="name"):
        SimCameraConfig("")
    with pytest.raises(ValueError, match="port"):
        SimCameraConfig("eih", port=70000)


def test_make_camera_builds_a_disconnected_realsense_without_the_sdk():
    cam = make_camera(RealSenseCameraConfig("fixed", serial="123", fps=15), FixedMount(T_FIX))
    assert cam.serial == "123" and cam.fps == 15
    assert isinstance(cam, RealSenseCamera)
    members = ("intrinsics", "is_connected", "connect", "disconnect", "read", "__enter__")
    assert all(hasattr(Camera, m) and hasattr(RealSenseCamera, m) for m in (*members, "__exit__"))
    assert cam.name == "fixed"
    assert not cam.is_connected
    with pytest.raises(CameraNotConnected):
        cam.read()
    with pytest.raises(CameraNotConnected):
        _ = cam.intrinsics
    cam.disconnect()  # harmless when not connected


def test_realsense_validates_its_configuration():
    with pytest.raises(ValueError, match="width"):
        RealSenseCamera("fixed", mount=FixedMount(T_FIX), width=0)
    with pytest.raises(ValueError, match="not both"):
        RealSenseCamera("fixed", mount=FixedMount(T_FIX), serial="1", bag="x.bag")
    with pytest.raises(TypeError, match="pose"):
        RealSenseCamera("fixed", mount=T_FIX)


@pytest.mark.skipif(
    importlib.util.find_spec("pyrealsense2") is not None,
    reason="pyrealsense2 is installed; this checks the error raised when it is absent",
)
def test_realsense_without_the_sdk_names_the_extra():
    cam = RealSenseCamera("fixed", mount=FixedMount(T_FIX))
    with pytest.raises(CameraError, match=r"pickpoint\[realsense\]"):
        cam.connect()
    assert not cam.is_connected


def test_realsense_names_the_extra_when_the_import_fails(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # makes `import` raise ImportError
    with pytest.raises(CameraError, match=r"pip install 'pickpoint\[realsense\]'"):
        RealSenseCamera("fixed", mount=FixedMount(T_FIX)).connect()


# ----------------------------------------------------------------------------- fresh frames


class _Pipelined(CameraBase):
    """Frames that arrive a pipeline's length after their exposure: stamps as scripted, the
    clock at ``now`` (``None``: a backend that cannot tell the time)."""

    def __init__(self, stamps: list[float], now: float | None, mount=None):
        super().__init__("eih", mount=mount or FixedMount(T_FIX))
        self.stamps, self.now, self.reads = list(stamps), now, 0

    is_connected = True

    def clock(self) -> float | None:
        return self.now

    def read(self, timeout: float = 1.0) -> RGBDFrame:
        if not self.stamps:
            raise CameraTimeout("no frame")
        time.sleep(0.005)  # a frame period
        self.reads += 1
        return RGBDFrame(
            color=np.zeros((2, 2, 3), np.uint8),
            depth=np.zeros((2, 2), np.float32),
            intrinsics=Intrinsics(2, 2, 1.0, 1.0, 0.5, 0.5),
            T_base_cam=self._pose(),
            stamp=self.stamps.pop(0),
            camera=self.name,
        )


def test_a_fresh_frame_was_exposed_after_the_call_not_merely_the_next_one():
    # 10.0 is now; the two frames in the pipe were exposed 0.4 and 0.1 s before: skipping one
    # (what capture did) would have returned one exposed while the arm still settled
    cam = _Pipelined([9.6, 9.9, 10.03, 10.06], now=10.0)
    frame = cam.read_fresh(timeout=1.0)
    assert frame.stamp == 10.03 and cam.reads == 3


def test_a_camera_without_a_clock_skips_the_frame_in_hand():
    cam = _Pipelined([9.6, 9.9, 10.03], now=None)
    assert cam.read_fresh(timeout=1.0).stamp == 9.9 and cam.reads == 2


class _Settling:
    """A mount that is read at these x offsets (m) in turn, then stays at the last."""

    def __init__(self, xs: list[float]):
        self.xs = list(xs)

    def pose(self) -> np.ndarray:
        T = T_FIX.copy()
        T[0, 3] += self.xs.pop(0) if len(self.xs) > 1 else self.xs[0]
        return T


def test_a_frame_taken_while_the_mount_moved_is_read_again():
    # read at the call, then with the frame: 1 mm apart (settling), then 0.05 mm, then still
    cam = _Pipelined([10.1] * 5, now=10.0, mount=_Settling([0.0, 0.001, 0.00105, 0.00105]))
    frame = cam.read_fresh(timeout=1.0)
    assert cam.reads == 2 and frame.T_base_cam[0, 3] == pytest.approx(T_FIX[0, 3] + 0.00105)


def test_a_mount_that_never_stands_still_is_a_timeout_that_says_so():
    cam = _Pipelined([10.1] * 1000, now=10.0, mount=_Settling([i * 1e-3 for i in range(1000)]))
    with pytest.raises(CameraTimeout, match=r"kept moving \(1\.00 mm in a frame's time"):
        cam.read_fresh(timeout=0.05)


def test_no_fresh_frame_in_time_is_a_timeout_that_says_how_stale():
    cam = _Pipelined([9.0] * 1000, now=10.0)
    with pytest.raises(
        CameraTimeout, match=r"exposed after the call within 0.05 s .*1\.000 s before"
    ):
        cam.read_fresh(timeout=0.05)


# ----------------------------------------------------------------------------- a stand-in SDK


class _Enum:
    def __init__(self, *names):
        for n in names:
            setattr(self, n, f"{type(self).__name__}.{n}")


def fake_rs(
    n_frames: int,
    color_format: str = "rgb8",
    w: int = 64,
    h: int = 48,
    domain: str = "global_time",
):
    """A module imitating the pyrealsense2 calls the backend makes; frames carry depth 1000
    units (1.0 m at the D415's 0.001 m/unit) and a colour ramp, stamped in ``domain``."""
    rs = types.ModuleType("pyrealsense2")
    rs.stream = _Enum("depth", "color")
    rs.format = _Enum("z16", "rgb8", "bgr8", "rgba8", "bgra8", "yuyv")
    rs.playback_status = _Enum("playing", "stopped")
    rs.timestamp_domain = _Enum("hardware_clock", "system_time", "global_time")
    log: dict = {"started": 0, "stopped": 0, "streams": [], "file": None}
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = 200
    rgb[..., 2] = 10

    class Frame:
        def __init__(self, data, fmt, k):
            self.data, self.fmt, self.k = data, fmt, k

        def __bool__(self):
            return True

        def get_data(self):
            return self.data

        def get_profile(self):
            return types.SimpleNamespace(format=lambda: self.fmt)

        def get_timestamp(self):
            return 1000.0 * (5 + self.k / 30)  # ms

        def get_frame_number(self):
            return self.k

        def get_frame_timestamp_domain(self):
            return getattr(rs.timestamp_domain, domain)

    class Frameset:
        def __init__(self, k):
            color = {"rgb8": rgb, "bgr8": rgb[..., ::-1]}[color_format]
            self.color = Frame(np.ascontiguousarray(color), getattr(rs.format, color_format), k)
            self.depth = Frame(np.full((h, w), 1000, np.uint16), rs.format.z16, k)

        def get_depth_frame(self):
            return self.depth

        def get_color_frame(self):
            return self.color

    class Playback:
        status = rs.playback_status.playing

        def set_real_time(self, on):
            log["real_time"] = on

        def current_status(self):
            return self.status

    playback = Playback()
    intr = types.SimpleNamespace(
        width=w, height=h, fx=50.0, fy=51.0, ppx=31.5, ppy=23.5, model="none", coeffs=[0.0] * 5
    )
    device = types.SimpleNamespace(
        first_depth_sensor=lambda: types.SimpleNamespace(get_depth_scale=lambda: 0.001),
        as_playback=lambda: playback,
    )
    stream = types.SimpleNamespace(
        as_video_stream_profile=lambda: types.SimpleNamespace(get_intrinsics=lambda: intr)
    )
    profile = types.SimpleNamespace(get_device=lambda: device, get_stream=lambda s: stream)

    class config:
        def enable_device(self, serial):
            log["serial"] = serial

        def enable_device_from_file(self, path, repeat_playback=True):
            log["file"], log["repeat"] = path, repeat_playback

        def enable_stream(self, *args):
            log["streams"].append(args)

    class pipeline:
        def __init__(self):
            self.k = 0

        def start(self, cfg):
            log["started"] += 1
            return profile

        def stop(self):
            log["stopped"] += 1

        def try_wait_for_frames(self, timeout_ms):
            if self.k >= n_frames:
                if log["file"] is not None:
                    playback.status = rs.playback_status.stopped
                return False, None
            self.k += 1
            return True, Frameset(self.k)

    class align:
        def __init__(self, to):
            assert to == rs.stream.color
            log["align"] = to

        def process(self, frames):
            return frames

    rs.config, rs.pipeline, rs.align = config, pipeline, align
    return rs, log


def test_realsense_live_frames_are_aligned_metric_and_stamped(monkeypatch):
    rs, log = fake_rs(n_frames=12)
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    cam = RealSenseCamera("fixed", serial="0042", mount=FixedMount(T_FIX), warmup_frames=2)
    with cam:
        assert cam.is_connected and log["serial"] == "0042"
        assert (rs.stream.color, 640, 480, rs.format.rgb8, 30) in log["streams"]
        assert (rs.stream.depth, 640, 480, rs.format.z16, 30) in log["streams"]
        assert cam.intrinsics.fx == 50.0 and cam.intrinsics.cy == 23.5
        assert cam.depth_scale == 0.001
        frame = cam.read(timeout=0.5)
        assert isinstance(frame, RGBDFrame)
        assert frame.depth.dtype == np.float32 and np.allclose(frame.depth, 1.0)
        assert frame.color[0, 0].tolist() == [200, 0, 10]
        assert np.array_equal(frame.T_base_cam, T_FIX)
        assert frame.stamp == pytest.approx(5 + 3 / 30)  # 2 warm-up frames discarded
        assert frame.camera == "fixed" and frame.meta["frame_number"] == 3
        for _ in range(9):
            cam.read()
        with pytest.raises(CameraTimeout):
            cam.read(timeout=0.01)
    assert not cam.is_connected and log["stopped"] == 1


@pytest.mark.parametrize(
    ("domain", "bag", "has_clock"),
    [("global_time", False, True), ("hardware_clock", False, False), ("global_time", True, False)],
)
def test_realsense_tells_the_time_only_in_the_hosts_clock(
    monkeypatch, tmp_path, domain, bag, has_clock
):
    rs, _ = fake_rs(n_frames=4, domain=domain)
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    path = tmp_path / "s.bag"
    path.write_bytes(b"")
    source = {"bag": path} if bag else {"serial": "0042", "warmup_frames": 0}
    with RealSenseCamera("eih", mount=FixedMount(T_FIX), **source) as cam:
        assert cam.clock() is None  # nothing read yet: the domain is not known
        cam.read()
        now = cam.clock()
        assert (now is not None) == has_clock
        if has_clock:
            assert now == pytest.approx(time.time(), abs=1.0)


def test_realsense_replays_a_bag_in_order_and_converts_bgr(monkeypatch, tmp_path):
    bag = tmp_path / "session.bag"
    bag.write_bytes(b"")
    rs, log = fake_rs(n_frames=3, color_format="bgr8")
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    with RealSenseCamera("eih", bag=bag, mount=FixedMount(T_FIX)) as cam:
        assert log["file"] == str(bag) and log["repeat"] is False and log["real_time"] is False
        frames = [cam.read() for _ in range(3)]
        assert [f.meta["frame_number"] for f in frames] == [1, 2, 3]  # no warm-up on replay
        assert frames[0].color[0, 0].tolist() == [200, 0, 10]  # BGR in the file, RGB out
        with pytest.raises(CameraEndOfStream):
            cam.read()


def test_realsense_missing_bag_is_a_camera_error(monkeypatch, tmp_path):
    rs, _ = fake_rs(n_frames=1)
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    with pytest.raises(CameraError, match="does not exist"):
        RealSenseCamera("eih", bag=tmp_path / "none.bag", mount=FixedMount(T_FIX)).connect()
