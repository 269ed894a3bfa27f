"""The live 3D scene in viser: the FR3 following its joints, both cameras (frusta at their
calibrated poses, with the newest images), every fruit (point clouds, C_fix, C_eih, G per
enabled method in the method's colour, the simulator's truth where the rig is simulated), the
planned pre-grasp and grasp poses and the current TCP.

A thread of its own redraws it at ``hz`` from what the service already has (the telemetry's
joints, an arm at rest once a second, the perception loop's newest snapshot, ``harvest.plan``
events): it reads, never waits on the loops, and a failed update is logged and the next one
tried. Node names come from :mod:`app.views.names`; the dashboard embeds the page viser serves
(``GET /api/v1/scene`` says where).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from app.service.perception import PerceptionSnapshot, RateMeter
from app.service.supervisor import ErrorLog, Supervised
from app.views import names as N
from app.views.snapshot import (
    RobotDeadband,
    SceneSources,
    cameras_of,
    fruits_of,
    match_truth,
)
from localisation.geometry import matrix_to_quat
from robot.visual import arm_poses

if TYPE_CHECKING:  # pinocchio: the scene is given its kinematics
    from robot.kinematics import FR3Kinematics

log = logging.getLogger(__name__)

IMAGE_WIDTH = 320  # px of the images shown in the frusta (the frames are 640 wide)
ROBOT_COLOUR = (225, 225, 228)
HAND_COLOUR = (60, 60, 64)
POINT_SIZE = 0.004  # m


def _pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(wxyz, position)`` of a 4×4 transform."""
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(T[:3, :3]).wxyz, T[:3, 3].copy()


def _small(image: np.ndarray) -> np.ndarray:
    import cv2

    h, w = image.shape[:2]
    if w <= IMAGE_WIDTH:
        return image
    return cv2.resize(image, (IMAGE_WIDTH, round(h * IMAGE_WIDTH / w)), cv2.INTER_AREA)


class Scene3D:
    """The viser server and its update thread.

    Args:
        kinematics: an :class:`robot.kinematics.FR3Kinematics` of the scene's own (its
            scratch buffers are not shared across threads).
        sources: what to show (:class:`SceneSources`).
        host, port: where viser serves its page (port 0: any free one; a taken port makes
            viser try the next ones: :attr:`port` is the one bound).
        hz: redraws per second.
    """

    def __init__(
        self,
        kinematics: FR3Kinematics,
        sources: SceneSources,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        hz: float = 15.0,
    ):
        self.kin, self.sources = kinematics, sources
        self.host, self.requested_port, self.period = host, port, 1.0 / hz
        self.rate = RateMeter()
        self.server = None
        self._links: dict[str, Any] = {}
        self._fruit_nodes: dict[int, dict[str, Any]] = {}
        self._plan: dict | None = None
        self._plan_drawn: dict | None = None
        self._seq: int | None = None
        self._robot_moved = RobotDeadband()  # an arm at rest is redrawn once a second
        self.thread = Supervised("scene", self._run)
        self.failures = ErrorLog(log, "3D scene update failed")

    @property
    def port(self) -> int | None:
        return self.server.get_port() if self.server is not None else None

    @property
    def clients(self) -> int:
        return len(self.server.get_clients()) if self.server is not None else 0

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        import viser

        self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        self._build_static()
        self.thread.start()
        log.info("3D scene at http://%s:%d/ (%.0f Hz)", self.host, self.port, 1 / self.period)

    def stop(self, timeout: float = 5.0) -> None:
        self.thread.stop(timeout)
        if self.server is not None:
            self.server.stop()

    def on_event(self, kind: str, data: Any) -> None:
        """An event bus listener: takes note of ``harvest.plan`` (drawn by the next update)."""
        if kind == "harvest.plan":
            self._plan = data

    # ------------------------------------------------------------------ building

    def _build_static(self) -> None:
        from robot.visual import FINGERS, fr3_link_meshes

        s = self.server.scene
        s.set_up_direction("+z")
        self.server.initial_camera.position = (1.7, -1.3, 1.3)  # the cell from the front left
        self.server.initial_camera.look_at = (0.45, 0.0, 0.4)
        s.add_grid(N.viser_name(N.GRID), width=3.0, height=3.0, cell_size=0.1, section_size=0.5)
        s.add_frame(N.viser_name(N.WORLD), show_axes=True, axes_length=0.15, axes_radius=0.004)
        s.add_frame(N.viser_name(N.ROBOT), show_axes=False)
        for m in fr3_link_meshes():
            colour = HAND_COLOUR if m.link in ("hand", *FINGERS) else ROBOT_COLOUR
            self._links[m.link] = s.add_mesh_simple(
                N.viser_name(N.robot_link(m.link)), m.vertices, m.faces, color=colour
            )
        s.add_frame(N.viser_name(N.FRUITS), show_axes=False)
        s.add_frame(N.viser_name(N.GRIPPER), show_axes=False)
        self._tcp = s.add_frame(N.viser_name(N.TCP), axes_length=0.08, axes_radius=0.003)
        self._pregrasp = s.add_frame(
            N.viser_name(N.PREGRASP), axes_length=0.06, axes_radius=0.004, visible=False
        )
        self._grasp = s.add_frame(
            N.viser_name(N.GRASP), axes_length=0.06, axes_radius=0.004, visible=False
        )
        self._cams: dict[str, Any] = {}
        self._legend = self.server.gui.add_html(self._legend_html())

    def _legend_html(self) -> str:
        methods = self.sources.methods()
        rows = [
            f'<span style="color:rgb{N.method_colour(m, methods)}">●</span> G: {m}' for m in methods
        ]
        rows += [
            f'<span style="color:rgb{N.SURFACE_COLOURS["fix"]}">●</span> C_fix (fixed camera)',
            f'<span style="color:rgb{N.SURFACE_COLOURS["eih"]}">●</span> C_eih (eye-in-hand)',
        ]
        if self.sources.truth is not None:
            rows.append(f'<span style="color:rgb{N.TRUTH_COLOUR}">◯</span> truth (simulator only)')
        return '<div style="font-size:0.85em">' + "<br>".join(rows) + "</div>"

    # ------------------------------------------------------------------ updating

    def _run(self, stop: threading.Event) -> None:
        next_t = time.monotonic()
        while not stop.is_set():
            try:
                self.update()
            except Exception as e:  # logged (rate-limited); the next tick tries again
                self.failures.report(e)
            next_t += self.period
            now = time.monotonic()
            if next_t < now:
                next_t = now
            stop.wait(next_t - now)

    def update(self) -> None:
        """One redraw (the thread calls it; a test may too)."""
        robot = self.sources.robot()
        snap = self.sources.snapshot()
        with self.server.atomic():
            if robot is not None:
                q, width = np.asarray(robot["q"], dtype=np.float64), robot.get("gripper_width")
                if self._robot_moved.moved(q, width):
                    self._draw_robot(q, width)
            if snap is not None and snap.seq != self._seq:
                self._seq = snap.seq
                self._draw_cameras(snap)
                self._draw_fruits(snap)
            if self._plan is not self._plan_drawn:
                self._draw_plan(self._plan)
        self.rate.tick()

    def _draw_robot(self, q: np.ndarray, gripper_width: float | None = None) -> None:
        poses = arm_poses(self.kin, q, gripper_width)
        for link, handle in self._links.items():
            if link in poses:
                handle.wxyz, handle.position = _pose(poses[link])
        self._tcp.wxyz, self._tcp.position = _pose(self.kin.fk(q, "tcp"))

    def _draw_cameras(self, snap: PerceptionSnapshot) -> None:
        for key, view in cameras_of(snap).items():
            k = view.intrinsics
            wxyz, pos = _pose(view.T_base_cam)
            image = _small(view.color)
            handle = self._cams.get(key)
            if handle is None:
                self.server.scene.add_frame(N.viser_name(N.camera(key)), show_axes=False)
                handle = self.server.scene.add_camera_frustum(
                    N.viser_name(N.camera_image(key)),
                    fov=2 * np.arctan2(k.height / 2, k.fy),
                    aspect=k.width / k.height,
                    scale=0.12,
                    color=N.SURFACE_COLOURS[key],
                    image=image,
                    format="jpeg",
                    jpeg_quality=70,
                )
                self._cams[key] = handle
            else:
                handle.image = image
            handle.wxyz, handle.position = wxyz, pos

    def _draw_fruits(self, snap: PerceptionSnapshot) -> None:
        s = self.server.scene
        methods = self.sources.methods()
        fruits = fruits_of(snap)
        truth = match_truth(fruits, self.sources.truth.fruits()) if self.sources.truth else {}
        seen = set()
        for f in fruits:
            seen.add(f.id)
            nodes = self._fruit_nodes.setdefault(f.id, {})
            if not nodes:
                nodes["frame"] = s.add_frame(N.viser_name(N.fruit(f.id)), show_axes=False)
            # path → (how to add it, what to add it with, what to update when it exists)
            wanted: dict[str, tuple[Callable[..., Any], dict, dict]] = {}
            for key, c in f.surface.items():
                colour = N.SURFACE_COLOURS[key]
                wanted[N.fruit_surface(f.id, key)] = (
                    s.add_icosphere,
                    {"radius": 0.006, "color": colour, "position": c},
                    {"position": c},
                )
            for key, cloud in f.clouds.items():
                points = cloud.astype(np.float32)
                wanted[N.fruit_cloud(f.id, key)] = (
                    s.add_point_cloud,
                    {"points": points, "colors": N.SURFACE_COLOURS[key], "point_size": POINT_SIZE},
                    {"points": points},
                )
            for m, g in f.g.items():
                colour = N.method_colour(m, methods)
                wanted[N.fruit_g(f.id, m)] = (
                    s.add_icosphere,
                    {"radius": 0.005, "color": colour, "position": g},
                    {"position": g},
                )
                region = f.region_95(m)
                if region is not None:  # a unit sphere scaled to the semi-axes
                    at = {"position": g, "wxyz": matrix_to_quat(region[1]), "scale": region[0]}
                    wanted[N.fruit_g_region(f.id, m)] = (
                        s.add_icosphere,
                        {"radius": 1.0, "color": colour, "wireframe": True, **at},
                        at,
                    )
            if f.id in truth:
                t = truth[f.id]
                wanted[N.fruit_truth(f.id)] = (
                    s.add_icosphere,
                    {"radius": 0.04, "color": N.TRUTH_COLOUR, "wireframe": True, "position": t},
                    {"position": t},
                )
            if f.centre is not None:
                above = f.centre + [0.0, 0.0, 0.06]
                wanted[N.fruit_label(f.id)] = (
                    s.add_label,
                    {"text": f"#{f.id}", "position": above},
                    {"position": above},
                )
            self._sync(nodes, wanted)
        for fid in list(self._fruit_nodes):
            if fid not in seen:  # removing the fruit's frame removes what is under it
                self._fruit_nodes.pop(fid)["frame"].remove()

    @staticmethod
    def _sync(
        nodes: dict[str, Any], wanted: dict[str, tuple[Callable[..., Any], dict, dict]]
    ) -> None:
        """Update the fruit's nodes that exist, add the new ones, and remove those no longer
        wanted (e.g. a method that stopped locating it)."""
        gone = [p for p in nodes if p != "frame" and p not in wanted]
        for path in sorted(gone, key=len, reverse=True):  # a child before its parent, which
            nodes.pop(path).remove()  # takes its children with it
        for path, (add, kwargs, update) in wanted.items():
            handle = nodes.get(path)
            if handle is None:
                nodes[path] = add(N.viser_name(path), **kwargs)
            else:
                for name, value in update.items():
                    setattr(handle, name, value)

    def _draw_plan(self, plan: dict | None) -> None:
        self._plan_drawn = plan
        for handle, key in ((self._pregrasp, "T_pregrasp"), (self._grasp, "T_grasp")):
            if plan is None:
                handle.visible = False
                continue
            handle.wxyz, handle.position = _pose(np.asarray(plan[key], dtype=np.float64))
            handle.visible = True
