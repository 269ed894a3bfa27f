"""Data types shared by the rig, perception and the service.

Conventions (DESIGN.md): SI units, 4×4 float64 homogeneous transforms named ``T_<to>_<from>``,
camera frames as in OpenCV (x right, y down, z forward), colour ``uint8 H×W×3`` RGB and depth
``float32 H×W`` in metres with 0 meaning "no depth".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

# The two cameras, the one vocabulary: perception, the cell, the views and the API key them so.
CameraKey = Literal["fix", "eih"]
CAMERA_KEYS: tuple[CameraKey, ...] = ("fix", "eih")
RIG_CAMERA: dict[CameraKey, str] = {"fix": "fixed", "eih": "eih"}  # the rig's and URLs' names
CAMERA_TITLE: dict[CameraKey, str] = {"fix": "fixed", "eih": "eye-in-hand"}  # in messages


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an undistorted image, in pixels.

    ``(u, v)`` pixel coordinates have their origin at the centre of the top-left pixel.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}×{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @property
    def K(self) -> np.ndarray:
        """The 3×3 camera matrix of the paper's Eq. 1."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view in degrees."""
        return (
            math.degrees(2 * math.atan(self.width / (2 * self.fx))),
            math.degrees(2 * math.atan(self.height / (2 * self.fy))),
        )

    @classmethod
    def from_fov(cls, width: int, height: int, fovy_deg: float) -> Intrinsics:
        """Square pixels, principal point at the image centre, vertical FOV in degrees."""
        f = height / (2 * math.tan(math.radians(fovy_deg) / 2))
        return cls(width, height, f, f, (width - 1) / 2, (height - 1) / 2)

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera at another resolution (e.g. a D415 mode)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
        )


@dataclass
class RGBDFrame:
    """One capture of an RGB-D camera, depth aligned to colour.

    Attributes:
        color: ``uint8 (H, W, 3)`` RGB.
        depth: ``float32 (H, W)`` metres along the optical axis, 0 where there is no depth.
        intrinsics: of the colour image (depth is aligned to it).
        T_base_cam: 4×4 pose of the camera in the base frame at capture, from calibration
            (and forward kinematics for the eye-in-hand camera), never from simulator truth.
        stamp: capture time in seconds (the sensor's clock).
        camera: the camera's name, ``"fixed"`` or ``"eih"``.
    """

    color: np.ndarray
    depth: np.ndarray
    intrinsics: Intrinsics
    T_base_cam: np.ndarray
    stamp: float
    camera: str
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        if self.color.shape != (h, w, 3) or self.color.dtype != np.uint8:
            raise ValueError(
                f"color must be uint8 ({h}, {w}, 3), got {self.color.dtype} {self.color.shape}"
            )
        if self.depth.shape != (h, w) or self.depth.dtype != np.float32:
            raise ValueError(
                f"depth must be float32 ({h}, {w}) metres, got {self.depth.dtype} "
                f"{self.depth.shape}"
            )
        if self.T_base_cam.shape != (4, 4):
            raise ValueError(f"T_base_cam must be 4×4, got {self.T_base_cam.shape}")


@dataclass(frozen=True)
class Detection:
    """One detected object in an image.

    Attributes:
        bbox_xyxy: ``(x0, y0, x1, y1)`` in original-image pixels (continuous coordinates: the
            top-left pixel spans 0…1), ``x1 > x0``, ``y1 > y0``.
        score: confidence in [0, 1].
        class_id: the model's class index.
        class_name: the model's name for it ("orange" for the shipped model).
    """

    bbox_xyxy: tuple[float, float, float, float]
    score: float
    class_id: int
    class_name: str

    @property
    def centre(self) -> tuple[float, float]:
        """Box centre ``(u, v)`` in pixel-centre coordinates (what :func:`geometry.deproject`
        takes): the continuous centre minus half a pixel."""
        x0, y0, x1, y1 = self.bbox_xyxy
        return ((x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5)

    @property
    def width(self) -> float:
        return self.bbox_xyxy[2] - self.bbox_xyxy[0]

    @property
    def height(self) -> float:
        return self.bbox_xyxy[3] - self.bbox_xyxy[1]
