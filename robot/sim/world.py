"""The simulated world drawn from a scenario and its seed: pure numbers, no MuJoCo.

:func:`generate_world` places fruit, stems, branches and leaves; :func:`nominal_extrinsics` is
the cell's starting calibration (what a person would have measured) and
:func:`true_extrinsics` the mounting the rig really renders from — the nominal one moved by the
scenario's calibration error in a seeded direction. Perception only ever gets the former.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from localisation import geometry as g
from robot.sim.scenario import Scenario, TreeConfig

# Front branches keep this much room around every fruit (m from its surface to the branch's):
# about the Franka Hand's half-opening, so that the fingers can close around a fruit.
FRONT_BRANCH_CLEARANCE = 0.045

# A camera looking straight down: optical axis −z_base, image right −y_base, image down −x_base.
R_DOWN = np.column_stack([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class Fruit:
    """One fruit as placed (metres, base frame). ``radii`` are the ellipsoid semi-axes along the
    fruit's own axes (``R_base_fruit``); a sphere has three equal radii."""

    id: int
    centre: np.ndarray
    radii: np.ndarray
    R_base_fruit: np.ndarray
    stem_anchor: np.ndarray  # where the stem joins the branch
    mass: float
    colour: tuple[float, float, float]

    @property
    def radius(self) -> float:
        """Mean radius, metres."""
        return float(np.mean(self.radii))


@dataclass(frozen=True)
class Capsule:
    """A branch: ``fruit`` is the id of the fruit whose stem it carries, None for an extra
    branch (``front`` when it grows towards the robot)."""

    start: np.ndarray
    end: np.ndarray
    radius: float
    fruit: int | None = None
    front: bool = False


@dataclass(frozen=True)
class Leaf:
    """A leaf blade; ``occludes`` is the id of the fruit it hangs in front of, if any."""

    centre: np.ndarray
    half_size: tuple[float, float]
    R: np.ndarray
    colour: tuple[float, float, float]
    occludes: int | None = None


@dataclass(frozen=True)
class World:
    scenario: Scenario
    fruits: list[Fruit]
    branches: list[Capsule]
    leaves: list[Leaf] = field(default_factory=list)


def rng_for(scenario: Scenario, purpose: str) -> np.random.Generator:
    """A generator for one purpose, so that e.g. adding leaves does not move the fruit."""
    return np.random.default_rng([scenario.seed, _salt(purpose)])


def _salt(purpose: str) -> int:
    return int.from_bytes(purpose.encode()[:8].ljust(8, b"\0"), "little")


def nominal_extrinsics(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The starting calibration: ``(T_base_fix, T_flange_eih)``, as the scenario states them."""
    fix = scenario.cameras.fixed
    T_base_fix = g.make_transform(g.rot_y(np.radians(fix.rotation_y_deg)) @ R_DOWN, fix.position)
    eih = scenario.cameras.eih
    T_flange_eih = g.look_at(np.array(eih.position), np.array(eih.look_at), np.array(eih.up))
    return T_base_fix, T_flange_eih


def true_extrinsics(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The mounting the rig renders from: nominal ⊕ the calibration error. Evaluation only."""
    T_base_fix, T_flange_eih = nominal_extrinsics(scenario)
    err = scenario.calibration_error
    rng = np.random.default_rng([err.mount_seed, _salt("calib")])
    return (
        T_base_fix @ _perturbation(rng, err.fixed_translation_mm, err.fixed_rotation_deg),
        T_flange_eih @ _perturbation(rng, err.eih_translation_mm, err.eih_rotation_deg),
    )


def _perturbation(rng: np.random.Generator, mm: float, deg: float) -> np.ndarray:
    t = _unit(rng) * mm * 1e-3
    R = g.rotvec_to_matrix(_unit(rng) * np.radians(deg))
    return g.make_transform(R, t)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def generate_world(scenario: Scenario) -> World:
    """Place fruit, branches and leaves for ``scenario`` (deterministic in its seed)."""
    fruits = _place_fruit(scenario)
    branches = _branches(scenario, fruits)
    leaves = _leaves(scenario, fruits)
    return World(scenario, fruits, branches, leaves)


def _place_fruit(scenario: Scenario) -> list[Fruit]:
    cfg = scenario.fruit
    rng = rng_for(scenario, "fruit")
    lo, hi = np.array(cfg.region_min), np.array(cfg.region_max)
    trunk = np.array(scenario.tree.trunk_position)
    fruits: list[Fruit] = []
    attempts = 0
    while len(fruits) < cfg.count:
        attempts += 1
        if attempts > 20000:
            raise ValueError(
                f"fruit: could not place {cfg.count} fruit with min_gap {cfg.min_gap} m in the "
                f"region; placed {len(fruits)} (enlarge the region or lower the count)"
            )
        free = cfg.count - cfg.neighbours  # placed on their own; the rest beside one of them
        r = float(
            np.clip(rng.normal(cfg.radius_mean, cfg.radius_sd), cfg.radius_min, cfg.radius_max)
        )
        if cfg.shape == "ellipsoid":
            radii = r * (1 + rng.uniform(-cfg.axis_spread, cfg.axis_spread, size=3))
            R = g.rotvec_to_matrix(np.array([0, 0, 1.0]) * rng.uniform(-np.pi, np.pi))
            R = R @ g.rotvec_to_matrix(_unit(rng) * rng.uniform(0, 0.3))
        else:
            radii, R = np.full(3, r), np.eye(3)
        bound = float(radii.max())
        if len(fruits) >= free:  # beside a free fruit, surfaces neighbour_gap apart, near level
            base = fruits[int(rng.integers(free))]
            a = rng.uniform(-np.pi / 6, np.pi / 6) + rng.choice([0.0, np.pi])
            d = np.array([rng.uniform(-0.3, 0.3), np.cos(a), np.sin(a)])
            c = base.centre + d / np.linalg.norm(d) * (bound + base.radii.max() + cfg.neighbour_gap)
            if np.any(c < lo) or np.any(c > hi):
                continue
        else:
            c = rng.uniform(lo, hi)
        if np.linalg.norm(c[:2] - trunk) < scenario.tree.trunk_radius + bound + 0.03:
            continue
        if min_gap_to(c, bound, fruits) < cfg.min_gap - 1e-9:
            continue
        top = c + R @ np.array([0.0, 0.0, radii[2]])  # the stem sits on the fruit's own top
        anchor = top + np.array([0.0, 0.0, cfg.stem_length])
        if scenario.tree.branch_clearance is not None and not _branches_clear(
            scenario.tree, c, bound, anchor, fruits
        ):
            continue
        volume = 4.0 / 3.0 * np.pi * float(np.prod(radii))
        jitter = rng.uniform(-cfg.colour_jitter, cfg.colour_jitter, size=3)
        colour = tuple(float(x) for x in np.clip(np.array(cfg.colour) + jitter, 0, 1))
        fruits.append(
            Fruit(
                id=len(fruits),
                centre=c,
                radii=radii,
                R_base_fruit=R,
                stem_anchor=anchor,
                mass=cfg.density * volume,
                colour=colour,
            )
        )
    return fruits


def _stem_branch(tree: TreeConfig, anchor: np.ndarray, fruit: int | None = None) -> Capsule:
    """The branch from the trunk to a stem's anchor, rising towards the trunk."""
    root = np.array([*tree.trunk_position, min(anchor[2] + 0.12, tree.trunk_height - 0.02)])
    end = anchor + np.array([0.0, 0.0, tree.branch_radius])
    return Capsule(root, end, tree.branch_radius, fruit=fruit)


def _branches_clear(
    tree: TreeConfig, c: np.ndarray, bound: float, anchor: np.ndarray, fruits: list[Fruit]
) -> bool:
    """Whether a fruit at ``c`` with its stem at ``anchor`` keeps ``tree.branch_clearance``
    between its branch and the other fruit, and between their branches and itself."""
    room = tree.branch_clearance + tree.branch_radius
    own = _stem_branch(tree, anchor)
    for f in fruits:
        other = _stem_branch(tree, f.stem_anchor)
        if segment_distance(f.centre, own.start, own.end) < f.radii.max() + room:
            return False
        if segment_distance(c, other.start, other.end) < bound + room:
            return False
    return True


def min_gap_to(c: np.ndarray, bound: float, fruits: list[Fruit]) -> float:
    """The smallest distance (m) from a sphere of radius ``bound`` at ``c`` to the bounding
    spheres of ``fruits`` (surface to surface; inf when there are none)."""
    return min(
        (np.linalg.norm(c - f.centre) - bound - f.radii.max() for f in fruits), default=np.inf
    )


def surface_gaps(fruits: list[Fruit]) -> list[tuple[int, int, float]]:
    """Every pair's distance between bounding spheres (m, surface to surface): for spheres the
    distance between the fruit's surfaces, for ellipsoids at most that."""
    return [
        (a.id, b.id, float(np.linalg.norm(a.centre - b.centre) - a.radii.max() - b.radii.max()))
        for i, a in enumerate(fruits)
        for b in fruits[i + 1 :]
    ]


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to the segment ``a``–``b`` (m)."""
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _branches(scenario: Scenario, fruits: list[Fruit]) -> list[Capsule]:
    """A branch from the trunk to each fruit's stem, rising towards the trunk, plus extras."""
    tree = scenario.tree
    rng = rng_for(scenario, "branches")
    trunk_xy = np.array(tree.trunk_position)
    out = [_stem_branch(tree, f.stem_anchor, f.id) for f in fruits]
    for _ in range(tree.extra_branches - tree.front_branches):
        z = rng.uniform(0.4, tree.trunk_height - 0.05)
        angle = rng.uniform(-np.pi, np.pi)
        length = rng.uniform(0.15, 0.35)
        root = np.array([*trunk_xy, z])
        tip = root + length * np.array([np.cos(angle), np.sin(angle), rng.uniform(0.1, 0.6)])
        if tip[0] < trunk_xy[0]:  # keep extra branches out of the arm's approach side
            tip[0] = trunk_xy[0] + (trunk_xy[0] - tip[0]) * 0.5
        out.append(Capsule(root, tip, tree.branch_radius * 1.3))
    return out + _front_branches(scenario, fruits)


def _front_branches(scenario: Scenario, fruits: list[Fruit]) -> list[Capsule]:
    """Extra branches growing from the trunk towards the robot, among the fruit, each at least
    FRONT_BRANCH_CLEARANCE from every fruit's surface: what a planner must go round."""
    tree = scenario.tree
    rng = rng_for(scenario, "front_branches")
    trunk_xy = np.array(tree.trunk_position)
    radius = tree.branch_radius * 1.3
    out: list[Capsule] = []
    for n in range(tree.front_branches):
        for _ in range(500):
            root = np.array([*trunk_xy, rng.uniform(0.3, tree.trunk_height - 0.05)])
            angle = np.pi + rng.uniform(-1.0, 1.0)  # towards −x, the robot's side
            d = np.array([np.cos(angle), np.sin(angle), rng.uniform(-0.2, 0.5)])
            tip = root + rng.uniform(0.2, 0.45) * d / np.linalg.norm(d)
            clear = all(
                segment_distance(f.centre, root, tip)
                > f.radii.max() + radius + FRONT_BRANCH_CLEARANCE
                for f in fruits
            )
            # reaching in among the fruit (past the farthest's x), not over the robot's base
            if clear and 0.4 < tip[0] < scenario.fruit.region_max[0]:
                out.append(Capsule(root, tip, radius, front=True))
                break
        else:
            raise ValueError(
                f"tree.front_branches: placed {n} of {tree.front_branches} branches "
                f"{FRONT_BRANCH_CLEARANCE} m clear of every fruit; lower the count or spread "
                "the fruit"
            )
    return out


def _leaves(scenario: Scenario, fruits: list[Fruit]) -> list[Leaf]:
    tree = scenario.tree
    rng = rng_for(scenario, "leaves")
    lo, hi = np.array(tree.canopy_min), np.array(tree.canopy_max)
    leaves: list[Leaf] = []

    def clear_of_fruit(p: np.ndarray, margin: float) -> bool:
        return all(np.linalg.norm(p - f.centre) > f.radii.max() + margin for f in fruits)

    tries = 0
    while len(leaves) < tree.leaves and tries < tree.leaves * 50:
        tries += 1
        p = rng.uniform(lo, hi)
        if clear_of_fruit(p, tree.leaf_size[0] + 0.01):
            leaves.append(_leaf(rng, p, tree))
    # Occluders: leaves hanging just in front of a fruit, between it and the robot side.
    n_occ = round(tree.occluding_leaves_per_fruit * len(fruits))
    retry = rng_for(scenario, "occluder_retries")
    for i in range(n_occ):
        f = fruits[i % len(fruits)]
        r = f.radii.max()
        for k in range(tree.occluder_tries):  # a retry draws from a generator of its own
            draw = rng if k == 0 else retry  # so that the first tries are as they always were
            offset = np.array([-(r + draw.uniform(0.015, 0.04)), *draw.uniform(-r, r, size=2)])
            p = f.centre + offset
            if clear_of_fruit(p, tree.leaf_size[1] * 0.3):
                leaves.append(_leaf(draw, p, tree, facing_x=True, occludes=f.id))
                break
    return leaves


def _leaf(
    rng: np.random.Generator,
    p: np.ndarray,
    tree: TreeConfig,
    facing_x: bool = False,
    occludes: int | None = None,
) -> Leaf:
    scale = rng.uniform(0.7, 1.3)
    size = (tree.leaf_size[0] * scale, tree.leaf_size[1] * scale)
    if facing_x:  # blade roughly perpendicular to x, so it occludes the view from the robot
        R = g.rot_y(np.pi / 2 + rng.normal(0, 0.3)) @ g.rot_z(rng.uniform(-np.pi, np.pi))
    else:
        R = g.rotvec_to_matrix(_unit(rng) * rng.uniform(0, np.pi))
    jitter = rng.uniform(-0.06, 0.06, size=3)
    colour = tuple(float(x) for x in np.clip(np.array(tree.leaf_colour) + jitter, 0, 1))
    return Leaf(p, size, R, colour, occludes)
