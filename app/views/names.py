"""The names of everything in the 3D scene, for viser (:mod:`app.views.scene`) and rerun
(:mod:`app.views.rerun_log`) alike: one scheme, owned here (DESIGN.md, "Scene names").

Paths follow the transform tree, so a child moves with its parent::

    world/grid                          the floor (viser)
    world/robot/<link>                  FR3 links (link0 … link7) and the hand
    world/fixed_cam                     fixed camera pose (calibration), T_base_fix
    world/fixed_cam/image               its pinhole and live image
    world/fixed_cam/image/{rgb,depth,detections}   (rerun)
    world/eih_cam, world/eih_cam/image  the eye-in-hand camera (FK + hand-eye)
    world/fruits/<id>/surface_{fix,eih} surface points C_fix, C_eih (base frame)
    world/fruits/<id>/cloud_{fix,eih}   the fruit's partial point clouds
    world/fruits/<id>/G/<method>        the picking point per localisation method
    world/fruits/<id>/G/<method>/region_95   its 95 % region, where the method gives one
    world/fruits/<id>/truth             the simulator's motion-capture centre (sim only)
    world/fruits/<id>/label             the fruit's id, as a text label
    world/gripper/pregrasp, grasp, tcp  planned pre-grasp and grasp poses; the current TCP

``<id>`` is the fruit's id in ``GET /fruits`` (its index in the newest perception result).
Paths carry no leading slash; viser's node names are the same with one (:func:`viser_name`).
Non-3D series (text logs, scalars) live beside ``world``: :data:`HARVEST_LOG`,
:func:`joint_series`, :func:`timing_series`.
"""

from __future__ import annotations

from localisation.types import CAMERA_KEYS

WORLD = "world"
GRID = "world/grid"
ROBOT = "world/robot"
FRUITS = "world/fruits"
GRIPPER = "world/gripper"
PREGRASP = "world/gripper/pregrasp"
GRASP = "world/gripper/grasp"
TCP = "world/gripper/tcp"

_CAMERA = {"fix": "world/fixed_cam", "eih": "world/eih_cam"}

HARVEST_LOG = "harvest/log"
EVENTS_LOG = "harvest/events"


def viser_name(path: str) -> str:
    """The viser node name of a scene path: ``world/robot`` → ``/world/robot``."""
    return "/" + path


def robot_link(link: str) -> str:
    return f"{ROBOT}/{link}"


def camera(key: str) -> str:
    """``world/fixed_cam`` (key ``fix``) or ``world/eih_cam`` (key ``eih``)."""
    try:
        return _CAMERA[key]
    except KeyError:
        raise ValueError(f"unknown camera {key!r}; cameras: {', '.join(CAMERA_KEYS)}") from None


def camera_image(key: str) -> str:
    return f"{camera(key)}/image"


def camera_rgb(key: str) -> str:
    return f"{camera_image(key)}/rgb"


def camera_depth(key: str) -> str:
    return f"{camera_image(key)}/depth"


def camera_detections(key: str) -> str:
    return f"{camera_image(key)}/detections"


def fruit(fruit_id: int) -> str:
    return f"{FRUITS}/{int(fruit_id)}"


def fruit_surface(fruit_id: int, key: str) -> str:
    """C_fix (key ``fix``) or C_eih (key ``eih``) of the fruit."""
    camera(key)  # validates the key
    return f"{fruit(fruit_id)}/surface_{key}"


def fruit_cloud(fruit_id: int, key: str) -> str:
    camera(key)
    return f"{fruit(fruit_id)}/cloud_{key}"


def fruit_g(fruit_id: int, method: str) -> str:
    return f"{fruit(fruit_id)}/G/{method}"


def fruit_g_region(fruit_id: int, method: str) -> str:
    """The 95 % region (an ellipsoid) of a method's G."""
    return f"{fruit_g(fruit_id, method)}/region_95"


def fruit_truth(fruit_id: int) -> str:
    return f"{fruit(fruit_id)}/truth"


def fruit_label(fruit_id: int) -> str:
    """The fruit's id, written beside it."""
    return f"{fruit(fruit_id)}/label"


def joint_series(index: int) -> str:
    """Joint position ``index`` (0-based; shown as ``joint1`` … ``joint7``), rad."""
    return f"robot/q/joint{index + 1}"


def timing_series(stage: str) -> str:
    """A perception stage's duration, ms."""
    return f"timings/{stage}"


# A colour per localisation method (RGB, 0–255), the same in both viewers and the dashboard's
# legend; methods not listed take one from PALETTE by their position.
METHOD_COLOURS = {
    "eye_in_hand": (230, 159, 0),
    "eye_in_hand_ray": (240, 200, 80),
    "analytical": (86, 180, 233),
    "analytical_ray": (0, 114, 178),
    "sphere_fit": (0, 158, 115),
    "sphere_fit_free": (120, 200, 160),
}
PALETTE = (
    (204, 121, 167),
    (213, 94, 0),
    (148, 103, 189),
    (140, 86, 75),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (31, 119, 180),
)
TRUTH_COLOUR = (255, 0, 255)  # the simulator's truth: magenta, never a method's colour
SURFACE_COLOURS = {"fix": (255, 80, 80), "eih": (80, 120, 255)}


def method_colour(method: str, methods: list[str] | tuple[str, ...] = ()) -> tuple[int, int, int]:
    """The colour of ``method``; unlisted ones by their index in ``methods``."""
    if method in METHOD_COLOURS:
        return METHOD_COLOURS[method]
    k = list(methods).index(method) if method in methods else sum(map(ord, method))
    return PALETTE[k % len(PALETTE)]
