"""Rerun recordings: what the cell saw and did, to ``.rrd`` files for ``pickpoint replay``.

:class:`Recorder` owns the mapping of the cell's data onto rerun entities, with the paths of
:mod:`app.views.names` (the 3D scene's scheme): camera poses as ``Transform3D`` on
``world/<cam>``, the ``Pinhole`` (static) on ``world/<cam>/image`` and the colour (JPEG),
depth and boxes under it; the FR3's link meshes (static) moved by transforms; fruit points,
clouds, G per method and the simulator's truth; the planned grasp and the TCP; harvest events
as a text log; joint positions and perception timings as scalars.

Timelines are explicit and stamped with capture time, not log time: ``capture_time`` (wall
clock of the capture or sample, everything), ``perception_seq`` (the perception cycle) and
``robot_time`` (the controller's clock, joint samples). A default blueprint opens the 3D view
beside both camera views. The caller flushes (:meth:`Recorder.flush`) at least once a second,
so a crash loses at most the last second. One thread logs to one recorder: rerun's time is
per thread.
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from app.views import names as N
from app.views.snapshot import CameraView, FruitView
from localisation.geometry import matrix_to_quat

if TYPE_CHECKING:  # imported where it runs
    import rerun.blueprint as rrb

log = logging.getLogger(__name__)

APPLICATION_ID = "pickpoint"
CAPTURE_TIME = "capture_time"
PERCEPTION_SEQ = "perception_seq"
ROBOT_TIME = "robot_time"
TIMELINES = (CAPTURE_TIME, PERCEPTION_SEQ, ROBOT_TIME)
MAX_CLOUD_POINTS = 300  # per fruit and camera: enough to see the cloud, small on disk


def blueprint() -> rrb.Blueprint:
    """The viewer's layout: the 3D scene, both cameras, the harvest log and the joints."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=N.WORLD, name="cell (3D)"),
            rrb.Vertical(
                rrb.Spatial2DView(origin=N.camera_image("fix"), name="fixed camera"),
                rrb.Spatial2DView(origin=N.camera_image("eih"), name="eye-in-hand camera"),
                rrb.Tabs(
                    rrb.TextLogView(origin="harvest", name="harvest log"),
                    rrb.TimeSeriesView(origin="robot", name="joints (rad)"),
                    rrb.TimeSeriesView(origin="timings", name="perception (ms)"),
                ),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def session_file(
    folder: Path,
    session_id: int | None,
    started: dt.datetime | None = None,
    *,
    cell: str | None = None,
) -> Path:
    """``<folder>/<UTC start>[-<cell>]-session<id>.rrd`` (a plain file name, as ``/recordings``
    lists; the cell, ``PICKPOINT_CELL_ID``, is a slug safe in it)."""
    started = started or dt.datetime.now(dt.UTC)
    tag = f"session{session_id}" if session_id is not None else "session"
    tag = f"{cell}-{tag}" if cell is not None else tag
    return Path(folder) / f"{started:%Y%m%dT%H%M%SZ}-{tag}.rrd"


def _jpeg(rgb: np.ndarray, quality: int = 80) -> bytes:
    import cv2

    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def _transform(T: np.ndarray):
    import rerun as rr

    T = np.asarray(T, dtype=np.float64)
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


class Recorder:
    """One ``.rrd`` file (see the module docstring).

    Args:
        path: the file; its folder is made.
        name: the recording's name shown by the viewer (e.g. ``serve`` or ``collect``).
        robot_meshes: log the FR3's link meshes (static) so the arm shows in 3D.
    """

    def __init__(self, path: Path, *, name: str = "serve", robot_meshes: bool = True):
        import rerun as rr

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
        self.rec.save(self.path, default_blueprint=blueprint())
        self.rec.send_recording_name(name)
        self.rec.log(N.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._pinholes: set[str] = set()
        self._fruits: set[int] = set()
        self._g_paths: dict[int, set[str]] = {}
        if robot_meshes:
            self._log_robot_meshes()
        log.info("recording to %s", self.path)

    # ------------------------------------------------------------------ time

    def at(self, t: float, *, seq: int | None = None, robot_time: float | None = None) -> None:
        """Stamp what follows with capture time ``t`` (unix s), and optionally a perception
        cycle or the controller's time (s)."""
        self.rec.reset_time()
        self.rec.set_time(CAPTURE_TIME, timestamp=t)
        if seq is not None:
            self.rec.set_time(PERCEPTION_SEQ, sequence=seq)
        if robot_time is not None:
            self.rec.set_time(ROBOT_TIME, duration=robot_time)

    # ------------------------------------------------------------------ what is logged

    def _log_robot_meshes(self) -> None:
        import rerun as rr

        from robot.visual import fr3_link_meshes

        for m in fr3_link_meshes():
            colour = (60, 60, 64) if m.link == "hand" else (225, 225, 228)
            self.rec.log(
                N.robot_link(m.link),
                rr.Mesh3D(
                    vertex_positions=m.vertices,
                    triangle_indices=m.faces,
                    albedo_factor=colour,
                ),
                static=True,
            )

    def robot(self, poses: Mapping[str, np.ndarray], q: np.ndarray, T_tcp: np.ndarray) -> None:
        """Link poses (``T_base_link``), the TCP pose and joint positions (rad)."""
        import rerun as rr

        for link, T in poses.items():
            self.rec.log(N.robot_link(link), _transform(T))
        self.rec.log(N.TCP, _transform(T_tcp), rr.TransformAxes3D(0.08))
        for i, v in enumerate(np.asarray(q, dtype=np.float64)):
            self.rec.log(N.joint_series(i), rr.Scalars(v))

    def camera(self, view: CameraView, *, image: bool = True, depth: bool = False) -> None:
        """The camera's pose, and its image, depth and boxes when asked (the pinhole once)."""
        import rerun as rr

        key = view.key
        if view.T_base_cam is not None:
            self.rec.log(N.camera(key), _transform(view.T_base_cam))
        if key not in self._pinholes:
            k = view.intrinsics
            self.rec.log(
                N.camera_image(key),
                rr.Pinhole(
                    image_from_camera=[[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1]],
                    resolution=[k.width, k.height],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=0.15,
                ),
                static=True,
            )
            self._pinholes.add(key)
        if image:
            self.rec.log(
                N.camera_rgb(key),
                rr.EncodedImage(contents=_jpeg(view.color), media_type="image/jpeg"),
            )
            self.rec.log(
                N.camera_detections(key),
                rr.Boxes2D(array=view.boxes, array_format=rr.Box2DFormat.XYXY, labels=view.labels),
            )
        if depth:
            mm = np.clip(np.round(view.depth * 1000.0), 0, 65535).astype(np.uint16)
            self.rec.log(N.camera_depth(key), rr.DepthImage(mm, meter=1000.0))

    def fruits(
        self,
        fruits: list[FruitView],
        methods: list[str],
        truth: Mapping[int, np.ndarray],
        *,
        clouds: bool = True,
    ) -> None:
        """Every fruit's surface points, G per method and truth, and with ``clouds`` its point
        clouds (at most MAX_CLOUD_POINTS each); fruits gone are cleared."""
        import rerun as rr

        ids = {f.id for f in fruits}
        for fid in self._fruits - ids:
            self.rec.log(N.fruit(fid), rr.Clear(recursive=True))
            self._g_paths.pop(fid, None)
        self._fruits = ids
        for f in fruits:
            for key, c in f.surface.items():
                colour = N.SURFACE_COLOURS[key]
                label = f"#{f.id} C_{key}"
                self.rec.log(
                    N.fruit_surface(f.id, key),
                    rr.Points3D([c], radii=0.005, colors=[colour], labels=[label]),
                )
            for key, cloud in f.clouds.items() if clouds else ():
                cloud = cloud[:: max(1, -(-len(cloud) // MAX_CLOUD_POINTS))]
                self.rec.log(
                    N.fruit_cloud(f.id, key),
                    rr.Points3D(cloud, radii=0.002, colors=[N.SURFACE_COLOURS[key]]),
                )
            paths = set()
            for m, g in f.g.items():
                path = N.fruit_g(f.id, m)
                paths.add(path)
                colour = N.method_colour(m, methods)
                self.rec.log(path, rr.Points3D([g], radii=0.005, colors=[colour], labels=[m]))
                region = f.region_95(m)
                if region is not None:
                    path = N.fruit_g_region(f.id, m)
                    paths.add(path)
                    half, axes = region
                    self.rec.log(
                        path,
                        rr.Ellipsoids3D(
                            centers=[g],
                            half_sizes=[half],
                            quaternions=[rr.Quaternion(xyzw=np.roll(matrix_to_quat(axes), -1))],
                            colors=[colour],
                            fill_mode="MajorWireframe",
                            labels=[f"{m} 95 % ({half[0] * 1e3:.1f} mm)"],
                        ),
                    )
            for gone in self._g_paths.get(f.id, set()) - paths:
                self.rec.log(gone, rr.Clear(recursive=False))
            self._g_paths[f.id] = paths
            if f.id in truth:
                self.rec.log(
                    N.fruit_truth(f.id),
                    rr.Points3D(
                        [truth[f.id]], radii=0.04, colors=[N.TRUTH_COLOUR], labels=["truth (sim)"]
                    ),
                )

    def truth(self, centres: Mapping[int, np.ndarray]) -> None:
        """The simulator's fruit centres by the simulator's ids (command recordings, which
        have no perception to match them to)."""
        import rerun as rr

        for fid, c in centres.items():
            self.rec.log(
                N.fruit_truth(fid),
                rr.Points3D([c], radii=0.04, colors=[N.TRUTH_COLOUR], labels=["truth (sim)"]),
            )

    def plan(self, plan: Mapping[str, Any]) -> None:
        """A ``harvest.plan``: the pre-grasp and grasp poses."""
        import rerun as rr

        self.rec.log(N.PREGRASP, _transform(plan["T_pregrasp"]), rr.TransformAxes3D(0.06))
        self.rec.log(N.GRASP, _transform(plan["T_grasp"]), rr.TransformAxes3D(0.06))

    def text(self, text: str, *, level: str = "INFO", path: str = N.HARVEST_LOG) -> None:
        import rerun as rr

        self.rec.log(path, rr.TextLog(text, level=level))

    def timings(self, timings_ms: Mapping[str, float]) -> None:
        import rerun as rr

        for stage, ms in timings_ms.items():
            self.rec.log(N.timing_series(stage), rr.Scalars(float(ms)))

    # ------------------------------------------------------------------ file

    def flush(self) -> None:
        self.rec.flush(timeout_sec=2.0)

    def close(self) -> None:
        """Flush and end the file (its footer); the stream is let go even when the flush
        fails (a full disk times it out), and then the flush's error is raised."""
        try:
            self.rec.flush(timeout_sec=5.0)
        finally:
            self.rec.disconnect()
        log.info("recording closed: %s", self.path)
