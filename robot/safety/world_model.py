"""What the arm must not run into during one attempt: an occupancy octree of what the cameras
saw, and the cell's keep-out zones as primitives.

The octree holds the obstacle points of :func:`localisation.obstacles.obstacle_points` (both
cameras, leaf-green dropped, the target fruit left out, the arm's own links filtered with
:func:`robot.safety.clearance.without_arm`), one coal ``OcTree`` per kind so that the planner
can count them apart: ``rigid`` (bark, branches: they stop the hand) and ``fruit`` (other
fruit: they are knocked off). Its cells are :data:`RESOLUTION` (1 cm) cubes: the obstacle
points are voxelised at 1 cm already (:meth:`localisation.obstacles.Obstacles.merge`), the
D415's depth noise at half a metre is about as large, and a 1 cm branch still fills a cell.

A cell with no occupied neighbour among its 26 is dropped (:func:`denoise`): a flying pixel at
a leaf's edge is a lone cell, a branch or a fruit seen in depth is a connected run of them (this
stands where the hand check's "three points" threshold stood).

The target's own tree (``target``: G and the fruit's radius): the fingers close around the
fruit where its stem joins it, and the stem's branch is a stem's length (15 mm on the default
cell) from its top; a point of the fruit's own edge that the colour test calls bark, or G a
centimetre off, puts cells closer still. The rigid cells whose centres lie within the fruit's
radius plus :data:`OWN_REACH` of G are kept apart, as ``"the target's branch"`` (``own``):
the collision checker lets the hand and the held fruit (and nothing else) come to
:data:`robot.safety.collision.GRASP_MARGIN` of them, where every other pair keeps the full
margin. They are nowhere but beside the fruit, so only a hand closing on it (and the fruit it
pulls off) comes near them; the forearm, the wrist and every other cell keep the full margin.

The keep-out zones (:class:`robot.safety.keepout.Cylinder`: the trunk, posts) are coal
cylinders grown by the keep-out margin; they come from the cell's layout (the scenario on the
simulated cell, settings on a real one), never from the simulator's truth.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from localisation.obstacles import Obstacles
from robot.safety.keepout import Cylinder

RESOLUTION = 0.01  # m, the octree's cells
ZONE_MARGIN = 0.02  # m added to every keep-out zone (robot.safety.keepout.KeepOut's margin)
KINDS = ("rigid", "fruit")  # of octree; a keep-out zone's kind is "zone"
OWN_REACH = 0.025  # m beyond the target's radius: its stem (15 mm) and G's error (~10 mm)


@dataclass(frozen=True)
class Obstacle:
    """One object of the world: ``kind`` is ``"rigid"``, ``"fruit"`` or ``"zone"``; ``name``
    what a person calls it (``"tree trunk"``, ``"branches"``); ``placement`` in the base
    frame."""

    name: str
    kind: str
    geometry: coal.CollisionGeometry
    placement: pin.SE3
    centres: np.ndarray | None = None  # (M, 3) of the occupied octree cells (None: a primitive)
    own: bool = False  # the target's own branch (module docstring)


def denoise(points: np.ndarray, resolution: float = RESOLUTION) -> np.ndarray:
    """The cells' centres (``(M, 3)``, base frame) of the ``resolution`` cubes that ``points``
    occupy, less those with no occupied neighbour (a lone flying pixel)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return points
    raw = np.floor(points / resolution).astype(np.int64)
    lo = raw.min(axis=0) - 1
    span = raw.max(axis=0) - lo + 2  # (every neighbour's index stays within)
    key = np.unique(_keys(raw - lo, span))  # (sorted; one key per cell)
    cells = np.column_stack([key // (span[1] * span[2]), key // span[2] % span[1], key % span[2]])
    cells += lo
    keep = np.zeros(len(cells), dtype=bool)
    for offset in np.array(np.meshgrid(*[(-1, 0, 1)] * 3)).reshape(3, -1).T:
        if offset.any():
            near = _keys(cells - lo + offset, span)
            at = np.minimum(np.searchsorted(key, near), len(key) - 1)
            keep |= key[at] == near
    return (cells[keep] + 0.5) * resolution


def _keys(cells: np.ndarray, span: np.ndarray) -> np.ndarray:
    return (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]


class WorldModel:
    """The world of one attempt (see the module docstring).

    Args:
        rigid, fruit: ``(N, 3)`` obstacle points, base frame, metres (None: none seen).
        zones: the keep-out zones.
        resolution: the octree's cell size, metres.
        zone_margin: metres every zone is grown by.
        target: G (3,) and the target fruit's radius, m: its own branch kept apart.
    """

    def __init__(
        self,
        *,
        rigid: np.ndarray | None = None,
        fruit: np.ndarray | None = None,
        zones: Iterable[Cylinder] = (),
        resolution: float = RESOLUTION,
        zone_margin: float = ZONE_MARGIN,
        target: tuple[np.ndarray, float] | None = None,
    ):
        self.resolution, self.zone_margin = resolution, zone_margin
        self.zones, self.target = tuple(zones), target
        self.objects: list[Obstacle] = []
        for kind, points in (("rigid", rigid), ("fruit", fruit)):
            centres = denoise(np.empty((0, 3)) if points is None else points, resolution)
            own = np.zeros(len(centres), dtype=bool)
            if kind == "rigid" and target is not None:
                G, radius = np.asarray(target[0], dtype=np.float64), float(target[1])
                own = np.linalg.norm(centres - G, axis=1) < radius + OWN_REACH
            name = "branches" if kind == "rigid" else "other fruit"
            for part, label, is_own in ((~own, name, False), (own, "target's branch", True)):
                if part.any():
                    tree = coal.makeOctree(centres[part], resolution)
                    self.objects.append(
                        Obstacle(label, kind, tree, pin.SE3.Identity(), centres[part], is_own)
                    )
        for zone in self.zones:
            self.objects.append(_cylinder(zone, zone_margin))

    @classmethod
    def from_obstacles(
        cls,
        obstacles: Obstacles | None,
        zones: Iterable[Cylinder] = (),
        *,
        target: tuple[np.ndarray, float] | None = None,
        **kw: float,
    ) -> WorldModel:
        """The world of what the cameras saw (``obstacles``; None: nothing) and the zones,
        the ``target``'s own branch kept apart."""
        if obstacles is None:
            return cls(zones=zones, target=target, **kw)
        return cls(rigid=obstacles.rigid, fruit=obstacles.fruit, zones=zones, target=target, **kw)

    def cells(self, kind: str) -> int:
        """Occupied octree cells of ``kind`` (``"rigid"`` or ``"fruit"``)."""
        return sum(len(o.centres) for o in self.objects if o.kind == kind and o.centres is not None)

    def __repr__(self) -> str:
        zones = ", ".join(z.name for z in self.zones) or "-"
        return (
            f"WorldModel({self.cells('rigid')} rigid and {self.cells('fruit')} fruit cells of "
            f"{self.resolution * 1e3:.0f} mm, zones: {zones})"
        )


def _cylinder(zone: Cylinder, margin: float) -> Obstacle:
    """A vertical keep-out cylinder as a coal ``Cylinder`` (its axis is the local z) grown by
    ``margin`` all round."""
    height = zone.z_max - zone.z_min + 2 * margin
    centre = np.array([zone.x, zone.y, 0.5 * (zone.z_min + zone.z_max)])
    return Obstacle(
        zone.name, "zone", coal.Cylinder(zone.radius + margin, height), pin.SE3(np.eye(3), centre)
    )
