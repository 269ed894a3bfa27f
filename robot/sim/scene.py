"""Build the MuJoCo scene of the cell on top of franky-sim's FR3.

franky-sim's :class:`MujocoSimulator` holds an MJCF tree that may be extended before start;
this module adds the orchard from a :class:`World`: the tree (trunk and branches collide,
leaves only occlude), fruit on breakable stems (a ``connect`` equality per stem, broken by the
rig when its force passes the scenario's limit), the fixed and eye-in-hand cameras at their
*true* mounting, a bin, soil and lighting. :class:`SceneIndex` resolves the names to ids once
after compilation. Rendering speed and cached files: :mod:`robot.sim.assets`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from localisation import geometry as g
from localisation.types import RIG_CAMERA
from robot.calibration.board import DEFAULT_BOARD, BoardSpec
from robot.sim.assets import board_texture, decimate_robot, speed_up_rendering
from robot.sim.contact_log import LEAF_GAP, LEAF_SENSE_BIT
from robot.sim.scenario import Scenario
from robot.sim.world import World, true_extrinsics

if TYPE_CHECKING:  # franky-sim is imported where the scene is built (the `sim` extra)
    from franky_sim.mujoco_simulator import MujocoSimulator


ROBOT_PREFIX = "robot0_"
CAMERAS = tuple(RIG_CAMERA.values())  # the rig's camera names
BOARD = "calibration_board"
BOARD_STOWED = np.array([0.0, 0.0, -1.0])  # under the ground, out of every camera's view
FLANGE_IN_LINK7 = 0.107  # m, the flange is link7 translated along z
R_CV_TO_MJ = g.rot_x(np.pi)  # OpenCV camera frame (z forward, y down) → MuJoCo's (−z forward)


@dataclass
class SceneIndex:
    """Ids of the scene's named parts, resolved once after compilation."""

    fruit_body: np.ndarray  # (N,) body id per fruit
    fruit_geom: np.ndarray  # (N,) geom id per fruit
    fruit_joint_qpos: np.ndarray  # (N,) qpos address of each fruit's free joint
    fruit_joint_dof: np.ndarray  # (N,) dof address
    stem_eq: np.ndarray  # (N,) equality id per fruit's stem
    board_qpos: int  # qpos address of the calibration board's free joint
    board_dof: int
    arm_qpos: np.ndarray  # (7,) qpos addresses of the FR3's joints 1-7
    left_finger_geoms: np.ndarray
    right_finger_geoms: np.ndarray
    camera_id: dict[str, int]
    bin_lower: np.ndarray  # inner volume of the bin, base frame
    bin_upper: np.ndarray

    @classmethod
    def resolve(cls, model: mujoco.MjModel, world: World) -> SceneIndex:
        def body(name: str) -> int:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if i < 0:
                raise ValueError(f"body {name!r} not in the scene")
            return i

        n = len(world.fruits)
        fb = np.array([body(f"fruit{i}") for i in range(n)])
        fg = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"fruit{i}") for i in range(n)]
        )
        joints = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"fruit{i}") for i in range(n)
        ]
        eqs = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"stem{i}") for i in range(n)]

        def geoms_of(body_name: str) -> np.ndarray:
            b = body(ROBOT_PREFIX + body_name)
            return np.flatnonzero(
                (model.geom_bodyid == b) & ((model.geom_contype | model.geom_conaffinity) > 0)
            )

        s = world.scenario.bin
        (bx, by), (sx, sy, sz) = s.position, s.size
        board = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, BOARD)
        return cls(
            fruit_body=fb,
            fruit_geom=fg,
            fruit_joint_qpos=np.array([model.jnt_qposadr[j] for j in joints]),
            fruit_joint_dof=np.array([model.jnt_dofadr[j] for j in joints]),
            stem_eq=np.array(eqs),
            board_qpos=int(model.jnt_qposadr[board]),
            board_dof=int(model.jnt_dofadr[board]),
            arm_qpos=np.array(
                [
                    model.jnt_qposadr[model.joint(f"{ROBOT_PREFIX}fr3_joint{i}").id]
                    for i in range(1, 8)
                ]
            ),
            left_finger_geoms=geoms_of("left_finger"),
            right_finger_geoms=geoms_of("right_finger"),
            camera_id={c: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in CAMERAS},
            bin_lower=np.array([bx - sx / 2 + s.wall, by - sy / 2 + s.wall, s.wall]),
            bin_upper=np.array([bx + sx / 2 - s.wall, by + sy / 2 - s.wall, sz + 0.05]),
        )


def build_model(world: World) -> mujoco.MjModel:
    """The compiled scene without a libfranka server (for the camera process and tests)."""
    from franky_sim.mujoco_simulator import MujocoSimulator

    from robot.sim.franky_fixes import STABLE_KV

    sim = MujocoSimulator()
    sim.add_robot(initial_q=world.scenario.robot.initial_q, initial_hand_width=0.08, kv=STABLE_KV)
    build_scene(sim, world)
    sim.init()
    sim.start()
    return sim.model


def build_scene(sim: MujocoSimulator, world: World) -> None:
    """Add the orchard of ``world`` to franky-sim's MJCF tree (call before ``sim.init()``)."""
    sc = world.scenario
    root, wb = sim.scene, sim.worldbody
    speed_up_rendering(root)
    _grip_without_creep(root)
    decimate_robot(root)
    _ground_and_lights(root, wb, sc)
    T_base_fix, T_flange_eih = true_extrinsics(sc)
    _add_camera(wb, "fixed", T_base_fix, sc.cameras.fixed.fy, sc.cameras.fixed.height)
    link7 = next(
        b for b in wb.iter("body") if b.get("name") == ROBOT_PREFIX + "fr3_link7"
    )  # the eye-in-hand camera rides on link 7, between it and the flange
    T_link7_eih = g.make_transform(t=[0, 0, FLANGE_IN_LINK7]) @ T_flange_eih
    _add_camera(link7, "eih", T_link7_eih, sc.cameras.eih.fy, sc.cameras.eih.height)
    _add_tree(root, wb, world)
    _add_fruit(root, wb, world)
    _add_bin(wb, sc)
    _add_board(root, wb)


def _grip_without_creep(root: ET.Element) -> None:
    """MuJoCo's default pyramidal friction cone with soft contacts lets a squeezed fruit creep
    out of the fingers under gravity (seen: a 0.15 kg orange held at 2 × 33 N slid out in
    ~1.5 s). An elliptic cone with a high impedance ratio holds it, as a real hand does."""
    option = root.find("option")
    if option is None:
        option = ET.SubElement(root, "option")
    option.set("cone", "elliptic")
    option.set("impratio", "10")


def _ground_and_lights(root: ET.Element, wb: ET.Element, sc: Scenario) -> None:
    for tex in root.iter("texture"):
        if tex.get("name") == "ground_checker":
            tex.set("rgb1", "0.30 0.24 0.17")
            tex.set("rgb2", "0.34 0.28 0.20")
    for geom in wb.findall("geom"):
        if geom.get("name") == "ground":
            # A plane is drawn as a grid with the third size as spacing: franky-sim's 0.1 m
            # makes 40 000 quads and a third of the render time on the CPU.
            geom.set("size", "6 6 1")
    head = root.find("visual/headlight")
    a = sc.lighting.ambient
    head.set("ambient", f"{a} {a} {a}")
    for light in wb.findall("light"):
        light.set("castshadow", "false")
        d = np.array([float(x) for x in light.get("diffuse").split()]) * sc.lighting.intensity
        light.set("diffuse", " ".join(f"{min(x, 1.0):.3f}" for x in d))
        if light.get("name") == "rim_light":  # each light costs per-pixel shading on the CPU
            light.set("active", "false")
        if light.get("name") == "key_light":
            az, el = np.radians(sc.lighting.azimuth_deg), np.radians(sc.lighting.elevation_deg)
            direction = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            light.set("dir", _v(direction))


def _add_camera(parent: ET.Element, name: str, T_parent_cv: np.ndarray, fy: float, h: int):
    R_mj = T_parent_cv[:3, :3] @ R_CV_TO_MJ
    fovy = np.degrees(2 * np.arctan(h / 2 / fy))
    ET.SubElement(
        parent,
        "camera",
        name=name,
        pos=_v(T_parent_cv[:3, 3]),
        quat=_v(g.matrix_to_quat(R_mj)),
        fovy=f"{fovy:.6f}",
    )
    # A D415 body (99 × 23 × 20 mm) just behind the optical centre, for the 3D look.
    body_pos = T_parent_cv[:3, 3] - T_parent_cv[:3, 2] * 0.012
    ET.SubElement(
        parent,
        "geom",
        name=f"{name}_camera_body",
        type="box",
        size="0.0495 0.0115 0.01",
        pos=_v(body_pos),
        quat=_v(g.matrix_to_quat(T_parent_cv[:3, :3])),
        rgba="0.15 0.15 0.17 1",
        contype="0",
        conaffinity="0",
        mass="0",
    )


def _leaf_vertices(half_length: float, half_width: float, n: int = 12) -> np.ndarray:
    """A leaf blade: an n-gon ellipse with a 3 mm thick middle (a lens, 2n triangles)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rim = np.column_stack([half_length * np.cos(a), half_width * np.sin(a), np.zeros(n)])
    return np.vstack([rim, [[0, 0, 0.0015]], [[0, 0, -0.0015]]])


def _add_tree(root: ET.Element, wb: ET.Element, world: World) -> None:
    tree = world.scenario.tree
    bark = _rgba(tree.bark_colour)
    x, y = tree.trunk_position
    ET.SubElement(
        wb,
        "geom",
        name="trunk",
        type="cylinder",
        fromto=_v([x, y, 0.0, x, y, tree.trunk_height]),
        size=f"{tree.trunk_radius}",
        rgba=bark,
    )
    for i, b in enumerate(world.branches):
        ET.SubElement(
            wb,
            "geom",
            name=f"branch{i}",
            type="capsule",
            fromto=_v([*b.start, *b.end]),
            size=f"{b.radius}",
            rgba=bark,
        )
    # Leaves are a low-polygon lens mesh (a 12-gon blade), scaled per leaf (ellipsoid geoms
    # cost ~900 triangles each and dominated the fixed camera's render time); see contact_log.
    asset = root.find("asset")
    for i, leaf in enumerate(world.leaves):
        ET.SubElement(asset, "mesh", name=f"leaf{i}", vertex=_v(_leaf_vertices(*leaf.half_size)))
        ET.SubElement(
            wb,
            "geom",
            name=f"leaf{i}",
            type="mesh",
            mesh=f"leaf{i}",
            pos=_v(leaf.centre),
            quat=_v(g.matrix_to_quat(leaf.R)),
            rgba=_rgba(leaf.colour),
            contype="0",  # pushes nothing; listed when the robot passes through it
            conaffinity=str(LEAF_SENSE_BIT),
            margin=str(-LEAF_GAP),
            gap=str(LEAF_GAP),
            mass="0",
        )


def _add_fruit(root: ET.Element, wb: ET.Element, world: World) -> None:
    eq = root.find("equality")
    for f in world.fruits:
        body = ET.SubElement(wb, "body", name=f"fruit{f.id}", pos=_v(f.centre))
        ET.SubElement(body, "joint", name=f"fruit{f.id}", type="free", damping="0.002")
        shape = "sphere" if np.ptp(f.radii) == 0 else "ellipsoid"
        ET.SubElement(
            body,
            "geom",
            name=f"fruit{f.id}",
            type=shape,
            size=f"{f.radii[0]:.5f}" if shape == "sphere" else _v(f.radii),
            quat=_v(g.matrix_to_quat(f.R_base_fruit)),
            mass=f"{f.mass:.5f}",
            rgba=_rgba(f.colour),
            friction="1.2 0.02 0.002",
            condim="4",
        )
        top = f.R_base_fruit @ np.array([0.0, 0.0, f.radii[2]])
        ET.SubElement(
            body,
            "geom",
            name=f"stem{f.id}",
            type="capsule",
            fromto=_v([*top, *(f.stem_anchor - f.centre)]),
            size="0.0025",
            rgba="0.35 0.42 0.15 1",
            contype="0",
            conaffinity="0",
            mass="0",
        )
        ET.SubElement(
            eq,
            "connect",
            name=f"stem{f.id}",
            body1=f"fruit{f.id}",
            anchor=_v(f.stem_anchor - f.centre),
            solref="0.004 1",
        )


def _add_bin(wb: ET.Element, sc: Scenario) -> None:
    (bx, by), (sx, sy, sz), w = sc.bin.position, sc.bin.size, sc.bin.wall
    colour = "0.25 0.35 0.55 1"
    parts = {
        "bottom": ((bx, by, w / 2), (sx / 2, sy / 2, w / 2)),
        "wall_xm": ((bx - sx / 2 + w / 2, by, sz / 2), (w / 2, sy / 2, sz / 2)),
        "wall_xp": ((bx + sx / 2 - w / 2, by, sz / 2), (w / 2, sy / 2, sz / 2)),
        "wall_ym": ((bx, by - sy / 2 + w / 2, sz / 2), (sx / 2, w / 2, sz / 2)),
        "wall_yp": ((bx, by + sy / 2 - w / 2, sz / 2), (sx / 2, w / 2, sz / 2)),
    }
    for name, (pos, size) in parts.items():
        ET.SubElement(
            wb, "geom", name=f"bin_{name}", type="box", pos=_v(pos), size=_v(size), rgba=colour
        )


def _add_board(root: ET.Element, wb: ET.Element, spec: BoardSpec = DEFAULT_BOARD) -> None:
    """The ChArUco calibration board on a free joint with gravity compensation: it stays
    wherever the rig places it (``place_board``) and touches nothing (it only occludes).
    Its body frame is the board frame of :mod:`robot.calibration.board`; the printed face is
    the z = 0 plane, seen from −z, with a 4 mm backing behind it."""
    w, h = spec.size
    d = 0.004
    verts = [[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0], [0, 0, d], [w, 0, d], [w, h, d], [0, h, d]]
    uv = [[0, 0], [1, 0], [1, 1], [0, 1]] * 2
    front, back = [(0, 3, 2), (0, 2, 1)], [(4, 5, 6), (4, 6, 7)]  # front: normal −z
    sides = [(0, 1, 5), (0, 5, 4), (1, 2, 6), (1, 6, 5), (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7)]
    faces = front + back + sides
    asset = root.find("asset")
    ET.SubElement(asset, "texture", name=BOARD, type="2d", file=str(board_texture(spec)))
    ET.SubElement(asset, "material", name=BOARD, texture=BOARD, specular="0", shininess="0")
    ET.SubElement(asset, "mesh", name=BOARD, vertex=_v(verts), texcoord=_v(uv), face=_v(faces))
    body = ET.SubElement(wb, "body", name=BOARD, pos=_v(BOARD_STOWED), gravcomp="1")
    ET.SubElement(body, "joint", name=BOARD, type="free", damping="5")
    ET.SubElement(
        body, "inertial", pos=_v([w / 2, h / 2, d / 2]), mass="0.3", diaginertia="0.002 0.002 0.004"
    )
    ET.SubElement(
        body,
        "geom",
        name=BOARD,
        type="mesh",
        mesh=BOARD,
        material=BOARD,
        contype="0",
        conaffinity="0",
        mass="0",
    )


def _v(a: ArrayLike) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.ravel(a))


def _rgba(c: Sequence[float]) -> str:
    return f"{c[0]:.3f} {c[1]:.3f} {c[2]:.3f} 1"
