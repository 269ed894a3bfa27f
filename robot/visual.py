"""The FR3's look, for 3D views: each link's visual meshes from franky-sim's FR3 URDF, in the
link's frame, decimated for a browser (the rig's cached decimation, see
:func:`robot.sim.scene.decimated_meshes`).

The URDF names its visuals as COLLADA files; the same meshes ship as OBJ beside them, which
trimesh reads without extra packages (the hand only as the parts MuJoCo's model uses). Link
names are the kinematic model's (``link0`` … ``link7``, ``hand``), so a pose from
:meth:`robot.kinematics.FR3Kinematics.link_poses` (or ``fk(q, "hand")``) places each mesh.
"""

from __future__ import annotations

import functools
import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

URDF_PREFIX = "fr3_"
HAND_PARTS = tuple(f"hand_{i}_vis.obj" for i in range(5))  # no OBJ of hand_vis.dae as one
FINGER_PARTS = ("finger_0_vis.obj", "finger_1_vis.obj")  # nor of finger_vis.dae
FINGERS = ("leftfinger", "rightfinger")
FINGER_BASE_Z = 0.0584  # m: the finger joints' origin on the hand's z axis (the URDF's)
OPEN_WIDTH = 0.08  # m: drawn when the hand's width is not known


@dataclass(frozen=True)
class LinkMesh:
    link: str  # the kinematic model's link name, e.g. "link3" or "hand"
    vertices: np.ndarray  # (V, 3) float32, m, in the link's frame
    faces: np.ndarray  # (F, 3) uint32


def visual_urdf_path() -> Path:
    """franky-sim's full FR3 URDF (with visuals; the kinematics use its ``fr3_clean``)."""
    from robot.kinematics import fr3_urdf_path

    path = fr3_urdf_path().with_name("fr3.urdf")
    if not path.is_file():
        raise FileNotFoundError(f"franky-sim's FR3 URDF with visuals is missing at {path}")
    return path


def _origin(el: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if el is None:
        return T
    from scipy.spatial.transform import Rotation

    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def visual_files(urdf: Path | None = None) -> dict[str, list[tuple[Path, np.ndarray]]]:
    """Link → ``[(mesh file, T_link_mesh)]`` from the URDF's ``<visual>`` elements (the two
    fingers as ``leftfinger`` and ``rightfinger``: :func:`arm_poses` places them)."""
    urdf = urdf or visual_urdf_path()
    root = ET.parse(urdf).getroot()
    out: dict[str, list[tuple[Path, np.ndarray]]] = {}
    for link in root.iter("link"):
        name = link.get("name", "").removeprefix(URDF_PREFIX)
        for visual in link.iter("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            T = _origin(visual.find("origin"))
            src = urdf.parent / mesh.get("filename", "")
            obj = src.with_suffix(".obj")
            if obj.is_file():
                files = [obj]
            elif name == "hand" or name in FINGERS:
                parts = HAND_PARTS if name == "hand" else FINGER_PARTS
                files = [src.parent / p for p in parts if (src.parent / p).is_file()]
            else:
                log.warning("no OBJ for %s's visual %s: the link is left out", name, src.name)
                continue
            out.setdefault(name, []).extend((f, T) for f in files)
    return out


@functools.cache
def fr3_link_meshes() -> tuple[LinkMesh, ...]:
    """Every link's visual mesh (one per link, parts merged), decimated; cached."""
    import trimesh

    from robot.sim.scene import decimated_meshes

    files = visual_files()
    by_dir: dict[Path, list[str]] = {}
    for parts in files.values():
        for f, _ in parts:
            by_dir.setdefault(f.parent, []).append(f.name)
    small = {}
    for d, names in by_dir.items():
        small.update({d / k: v for k, v in decimated_meshes(d, names).items()})
    out = []
    for link, parts in files.items():
        meshes = []
        for f, T in parts:
            m = trimesh.load(small.get(f, f), force="mesh", process=False)
            m.apply_transform(T)
            meshes.append(m)
        merged = trimesh.util.concatenate(meshes)
        merged.merge_vertices()  # STL repeats each vertex per face
        out.append(
            LinkMesh(
                link,
                np.asarray(merged.vertices, dtype=np.float32),
                np.asarray(merged.faces, dtype=np.uint32),
            )
        )
    log.info("FR3 visual meshes: %d faces in %d links", sum(len(m.faces) for m in out), len(out))
    return tuple(out)


def arm_poses(kinematics, q: np.ndarray, gripper_width: float | None = None) -> dict:
    """``T_base_link`` of every link :func:`fr3_link_meshes` draws: the arm's links at ``q``,
    the hand, and each finger ``gripper_width / 2`` out from the hand's axis (open when the
    width is not known)."""
    poses = kinematics.link_poses(q)
    T_hand = kinematics.fk(q, "hand")
    poses["hand"] = T_hand
    half = (OPEN_WIDTH if gripper_width is None else float(gripper_width)) / 2
    for name, turn in zip(FINGERS, (0.0, np.pi), strict=True):
        c, s = np.cos(turn), np.sin(turn)
        T = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, FINGER_BASE_Z], [0, 0, 0, 1.0]])
        T[:3, 3] += T[:3, :3] @ np.array([0.0, half, 0.0])  # along the joint's axis (its y)
        poses[name] = T_hand @ T
    return poses
