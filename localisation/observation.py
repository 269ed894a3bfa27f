"""What a localiser sees of one fruit: both cameras' surface points, poses, rays and clouds.

All vectors are in the base frame, metres. An :class:`Observation` may be incomplete (a fruit
seen by one camera only); :func:`check_observation` says what is wrong with it, and every
localiser refuses such input with that message instead of returning a number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from localisation import geometry as g
from localisation.types import CAMERA_KEYS, CAMERA_TITLE

CAMERAS = CAMERA_KEYS
DEFAULT_RADIUS = 0.035  # m, the paper's artificial orange


@dataclass(frozen=True)
class Observation:
    """One fruit as seen by the fixed (``fix``) and eye-in-hand (``eih``) cameras.

    Attributes:
        c_fix, c_eih: (3,) surface points (box centre deprojected with depth), or None.
        T_base_fix, T_base_eih: 4×4 camera poses at capture (calibration, FK for eih).
        ray_fix, ray_eih: (3,) unit rays through the box centres, or None (then the optical
            axis stands in, as in the paper).
        cloud_fix, cloud_eih: (N, 3) partial point clouds, or None.
        radius: the fruit's nominal radius, metres.
        fruit_id: for bookkeeping only.
    """

    c_fix: np.ndarray | None
    c_eih: np.ndarray | None
    T_base_fix: np.ndarray | None
    T_base_eih: np.ndarray | None
    ray_fix: np.ndarray | None = None
    ray_eih: np.ndarray | None = None
    cloud_fix: np.ndarray | None = None
    cloud_eih: np.ndarray | None = None
    radius: float = DEFAULT_RADIUS
    fruit_id: int | None = None
    meta: dict = field(default_factory=dict, compare=False)

    def point(self, cam: str) -> np.ndarray | None:
        return getattr(self, f"c_{cam}")

    def pose(self, cam: str) -> np.ndarray | None:
        return getattr(self, f"T_base_{cam}")

    def optical_axis(self, cam: str) -> np.ndarray:
        """The camera's viewing direction (its z axis) in the base frame."""
        return np.asarray(self.pose(cam), dtype=np.float64)[:3, 2]

    def ray(self, cam: str) -> np.ndarray:
        """Unit ray through the box centre, or the optical axis when no ray was given."""
        r = getattr(self, f"ray_{cam}")
        if r is None:
            return self.optical_axis(cam)
        r = np.asarray(r, dtype=np.float64)
        return r / np.linalg.norm(r)

    def cloud(self, cam: str) -> np.ndarray:
        c = getattr(self, f"cloud_{cam}")
        return np.zeros((0, 3)) if c is None else np.asarray(c, dtype=np.float64).reshape(-1, 3)

    @cached_property
    def problems(self) -> dict[str, str | None]:
        """Per camera, why its part of the observation cannot be used (None when it can).

        Checked once: every method run on this observation asks (six or more per fruit in each
        perception cycle). The observation is frozen; its arrays are not to be changed after.
        """
        return {cam: _camera_problem(self, cam) for cam in CAMERAS}

    def fused_cloud(self, max_points: int) -> np.ndarray:
        """Both cameras' clouds stacked, at most ``max_points`` of them, evenly spaced through
        the stack; computed once per ``max_points`` (the sphere fits share it)."""
        cache = self.__dict__.setdefault("_fused", {})  # frozen: only the instance dict
        if max_points not in cache:
            pts = np.vstack([self.cloud(c) for c in CAMERAS])
            if len(pts) > max_points:
                pts = pts[np.linspace(0, len(pts) - 1, max_points).round().astype(int)]
            cache[max_points] = pts
        return cache[max_points]


def check_observation(obs: Observation, cameras: tuple[str, ...] = CAMERAS) -> str | None:
    """Why ``obs`` cannot be used with the given cameras, or None when it can."""
    if not (math.isfinite(obs.radius) and 0.005 < obs.radius < 0.2):
        return f"radius {obs.radius!r} m is not a plausible fruit radius (0.005–0.2 m)"
    for cam in cameras:
        if (why := obs.problems[cam]) is not None:
            return why
    return None


def _camera_problem(obs: Observation, cam: str) -> str | None:
    p, T = obs.point(cam), obs.pose(cam)
    if p is None:
        return f"no surface point from the {_name(cam)} camera"
    if T is None:
        return f"no pose for the {_name(cam)} camera"
    p = np.asarray(p, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        return f"c_{cam} must be 3 finite coordinates, got {np.asarray(p).tolist()}"
    if not g.is_rigid(T, tol=1e-4):
        return f"T_base_{cam} is not a finite rigid 4×4 transform"
    axis = T[:3, 2]
    z = float((p - T[:3, 3]) @ axis)  # the point's depth in the camera frame
    if z <= 0:
        return f"c_{cam} is behind the {_name(cam)} camera (z = {z:.3f} m in its frame)"
    r = getattr(obs, f"ray_{cam}")
    if r is not None:
        r = np.asarray(r, dtype=np.float64)
        if r.shape != (3,) or not np.isfinite(r).all() or r @ r < 1e-18:
            return f"ray_{cam} must be a finite non-zero 3-vector"
        if r @ axis <= 0:
            return f"ray_{cam} points behind the {_name(cam)} camera"
    c = getattr(obs, f"cloud_{cam}")
    if c is not None and not np.isfinite(np.asarray(c, dtype=np.float64)).all():
        return f"cloud_{cam} has non-finite points"
    return None


def _name(cam: str) -> str:
    return CAMERA_TITLE[cam]
