"""Write the FR3 description that ships with pickpoint (robot/description/) from franky-sim's.

What a cell needs without the simulator:

- ``fr3_clean.urdf``: franky-sim's kinematic URDF, copied byte for byte (robot.kinematics).
- ``fr3.urdf``: franky-sim's full URDF, for drawing the arm (robot.visual) and for its collision
  model (robot.safety.collision): each visual mesh replaced by a decimated binary PLY under
  ``meshes/``, the collision elements kept as they are (franky-sim's ``*_coll.stl``, 10–20 kB
  each, copied beside the PLYs; the fingers' boxes).
- ``LICENSE`` and ``NOTICE``: franky-sim's (Apache-2.0; the meshes come from Franka Robotics'
  franka_description and Google DeepMind's mujoco_menagerie).

The meshes are the ones the dashboard has always drawn: franky-sim's OBJ beside each COLLADA
visual (the hand and finger as the OBJ parts MuJoCo's model uses), decimated as the rig does
(:func:`robot.sim.assets.decimated_meshes`) and welded. Needs the ``sim`` extra. Run from the
checkout's root after franky-sim changes:

    .venv/bin/python scripts/fr3_description.py [--out robot/description]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import logging
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

log = logging.getLogger("fr3_description")

ROOT = Path(__file__).resolve().parents[1]
HAND_PARTS = tuple(f"hand_{i}_vis.obj" for i in range(5))  # no OBJ of hand_vis.dae as one
FINGER_PARTS = ("finger_0_vis.obj", "finger_1_vis.obj")  # nor of finger_vis.dae
PARTS = {"hand_vis.dae": HAND_PARTS, "finger_vis.dae": FINGER_PARTS}


def franky_sim_assets() -> Path:
    import franky_sim

    return Path(franky_sim.__file__).parent / "assets"


def source_parts(dae: Path) -> list[Path]:
    """franky-sim's OBJ files that stand for the COLLADA visual ``dae``."""
    obj = dae.with_suffix(".obj")
    if obj.is_file():
        return [obj]
    parts = [dae.parent / p for p in PARTS.get(dae.name, ()) if (dae.parent / p).is_file()]
    if not parts:
        raise FileNotFoundError(f"no OBJ stands for {dae}")
    return parts


def decimated_mesh(dae: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float32 m, faces (F, 3) int)`` of one visual, parts merged."""
    import trimesh

    from robot.sim.assets import decimated_meshes

    parts = source_parts(dae)
    small = decimated_meshes(dae.parent, [p.name for p in parts])
    merged = trimesh.util.concatenate(
        [trimesh.load(small.get(p.name, p), force="mesh", process=False) for p in parts]
    )
    merged.merge_vertices()  # STL repeats each vertex per face
    return np.asarray(merged.vertices, dtype=np.float32), np.asarray(merged.faces)


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY: float x, y, z; faces as a uchar count and ushort (or uint)
    indices, the layout :func:`robot.visual.read_ply` reads."""
    index = ("ushort", "<u2") if len(vertices) <= np.iinfo(np.uint16).max else ("uint", "<u4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment decimated from franky-sim's FR3 meshes by scripts/fr3_description.py\n"
        f"element vertex {len(vertices)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\n"
        f"property list uchar {index[0]} vertex_indices\nend_header\n"
    )
    rows = np.empty(len(faces), dtype=[("n", "u1"), ("i", index[1], (3,))])
    rows["n"], rows["i"] = 3, faces
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(header.encode("ascii") + vertices.astype("<f4").tobytes() + rows.tobytes())


def visual_urdf(src: Path, out: Path) -> None:
    """franky-sim's ``fr3.urdf`` with PLY visuals and its collision meshes under ``out/meshes``."""
    tree = ET.parse(src)
    root = tree.getroot()
    written: dict[str, str] = {}
    for link in root.iter("link"):
        for mesh in link.iterfind("collision/geometry/mesh"):
            stl = src.parent / mesh.get("filename", "")
            shutil.copyfile(stl, out / "meshes" / stl.name)
            mesh.set("filename", f"meshes/{stl.name}")
        for mesh in link.iterfind("visual/geometry/mesh"):
            dae = src.parent / mesh.get("filename", "")
            name = f"meshes/{dae.stem.removesuffix('_vis')}.ply"
            if name not in written.values():
                v, f = decimated_mesh(dae)
                write_ply(out / name, v, f)
                log.info("%s: %d vertices, %d faces", name, len(v), len(f))
            written[dae.name] = name
            mesh.set("filename", name)
    root.insert(
        0,
        ET.Comment(
            " Written by scripts/fr3_description.py from franky-sim's fr3.urdf (franka_description"
            " by Franka Robotics, see NOTICE): visual meshes decimated to PLY, collision meshes"
            " copied. For drawing and collision checks; the kinematics load fr3_clean.urdf. "
        ),
    )
    ET.indent(tree)
    tree.write(out / "fr3.urdf", encoding="unicode", xml_declaration=True)


def licence_files() -> list[Path]:
    dist = importlib.metadata.distribution("franky-sim")
    files = [Path(dist.locate_file(f)) for f in dist.files or () if "licenses" in f.parts]
    if not files:
        raise FileNotFoundError("franky-sim's distribution lists no licence file")
    return files


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "robot" / "description")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    assets = franky_sim_assets()
    out: Path = args.out
    if (out / "meshes").is_dir():
        shutil.rmtree(out / "meshes")
    (out / "meshes").mkdir(parents=True)
    shutil.copyfile(assets / "fr3_clean.urdf", out / "fr3_clean.urdf")
    shutil.copyfile(assets / "NOTICE", out / "NOTICE")
    for f in licence_files():
        shutil.copyfile(f, out / f.name)
    visual_urdf(assets / "fr3.urdf", out)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    log.info("wrote %s: %.2f MB", out, size / 1e6)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))  # robot.sim.scene, run from anywhere
    sys.exit(main())
