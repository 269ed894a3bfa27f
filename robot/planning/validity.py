"""A :class:`~robot.planning.joint_planner.StateValidity` over the keep-out zones and obstacle
spheres, until the whole-robot collision checker replaces it (and beside it, in the benchmark).

:class:`SphereValidity` sees the arm as :mod:`robot.safety.keepout` does — spheres along the
links (its ``ARM_SEGMENTS``, the upper arm added) and along the hand from the flange to the
fingertips — and checks them against the :class:`~robot.safety.keepout.KeepOut`'s zones with
its margin, and against obstacle spheres (points of the tree with a radius), in one vectorised
step per configuration or per segment. A segment is checked at samples (not continuously):
at least :data:`robot.safety.keepout.JOINT_PATH_SAMPLES` of them, at the same fractions of the
segment as :meth:`KeepOut.check_joint_path`, so a segment free here passes that check too, and
more where a joint moves further than ``max_step_rad`` between samples. Between two samples a
point of the arm moves at most ``max_step_rad`` × Σᵢ rᵢ, rᵢ the farthest the arm reaches from
joint i's axis (Σ ≈ 4 m for the FR3: up to 160 mm at the default 0.04 rad when every joint
moves a full step, far less in practice; the keep-out check's 24 samples of a 2 rad move are
twice as far apart). So this checker is sampled and its bound loose, stated, not proven away;
the whole-robot checker is to be the continuous one.
"""

from __future__ import annotations

import numpy as np

from robot.kinematics import Q_HOME, FR3Kinematics
from robot.safety.keepout import (
    ARM_SEGMENTS,
    FINGERTIP_BEYOND_TCP,
    HAND_RADIUS,
    JOINT_PATH_SAMPLES,
    KeepOut,
)

UPPER_ARM = ("link2", "link3", 0.075)  # beside keep-out's chain: the tree can reach it
HAND_SPHERES = 5


class SphereValidity:
    """Spheres of the arm against keep-out zones and obstacle spheres (module docstring).

    Args:
        kinematics: the FR3 model.
        keepout: the zones and their margin (None: no zones).
        obstacles: (M, 3) obstacle centres, base frame, m.
        obstacle_radius: their radius, m (scalar or (M,)).
        margin: the clearance kept from obstacles, m (zones keep the keep-out's margin).
        max_step_rad: the largest joint step between a segment's samples.
    """

    def __init__(
        self,
        kinematics: FR3Kinematics,
        keepout: KeepOut | None = None,
        obstacles: np.ndarray | None = None,
        obstacle_radius: float | np.ndarray = 0.0,
        *,
        margin: float = 0.02,
        max_step_rad: float = 0.04,
    ):
        self.kinematics = kinematics
        self.zones = () if keepout is None else keepout.zones
        self.zone_margin = 0.0 if keepout is None else keepout.margin
        pts = np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, np.float64)
        self.obstacles = pts.reshape(-1, 3)
        self.obstacle_radius = np.broadcast_to(
            np.asarray(obstacle_radius, np.float64), (len(self.obstacles),)
        ).copy()
        self._obstacle_sq = np.einsum("ij,ij->i", self.obstacles, self.obstacles)
        self.margin = margin
        self.max_step_rad = max_step_rad
        self.configs_checked = 0  # configurations evaluated (a segment's samples included)
        segments = (UPPER_ARM, *ARM_SEGMENTS)
        names = sorted({n for a, b, _ in segments for n in (a, b)})
        self._fk = BatchFK(kinematics, [*names, "tcp"])
        poses = kinematics.link_poses(Q_HOME)  # rigid links: the sphere count per link is fixed
        self._segments = []
        for a, b, r in segments:
            length = np.linalg.norm(poses[b][:3, 3] - poses[a][:3, 3])
            n = max(2, int(np.ceil(length / r)) + 1)
            self._segments.append((a, b, np.linspace(0, 1, n)[None, :, None]))
        depth = kinematics.T_flange_tcp[2, 3]
        self._hand_s = np.linspace(-depth, FINGERTIP_BEYOND_TCP, HAND_SPHERES)[None, :, None]
        self.radii = np.concatenate(
            [
                np.full(s.shape[1], r)
                for (_, _, s), (_, _, r) in zip(self._segments, segments, strict=True)
            ]
            + [np.full(HAND_SPHERES, HAND_RADIUS)]
        )

    def spheres(self, qs: np.ndarray) -> np.ndarray:
        """(K, S, 3) sphere centres of the arm at each of ``qs`` (K, 7), base frame (``q``
        (7,) gives (S, 3)); their radii are :attr:`radii` (S,)."""
        qs = np.asarray(qs, np.float64)
        T = self._fk(np.atleast_2d(qs))
        p = {n: T[n][:, :3, 3][:, None, :] for n in T}
        parts = [p[a] + s * (p[b] - p[a]) for a, b, s in self._segments]
        parts.append(p["tcp"] + self._hand_s * T["tcp"][:, None, :3, 2])
        out = np.concatenate(parts, axis=1)
        return out[0] if qs.ndim == 1 else out

    def _free(self, centres: np.ndarray) -> bool:
        """``centres`` (K, S, 3): every sphere clear of the zones and the obstacles."""
        flat, radii = centres.reshape(-1, 3), np.tile(self.radii, len(centres))
        for zone in self.zones:
            # outside the cylinder's radius by the margin: clear whatever the height (the
            # clearance is at least the radial distance there); else the zone's own check
            radial = np.hypot(flat[:, 0] - zone.x, flat[:, 1] - zone.y) - zone.radius
            if np.all(radial - radii >= self.zone_margin):
                continue
            if np.any(zone.clearance(flat) - radii < self.zone_margin):
                return False
        if len(self.obstacles):
            d2 = (
                np.einsum("ij,ij->i", flat, flat)[:, None]
                + self._obstacle_sq[None, :]
                - 2.0 * flat @ self.obstacles.T
            )
            reach = radii[:, None] + self.obstacle_radius[None, :] + self.margin
            if np.any(d2 < reach * reach):
                return False
        return True

    def config_free(self, q: np.ndarray) -> bool:
        self.configs_checked += 1
        return self._free(self.spheres(np.atleast_2d(q)))

    def segment_free(self, q0: np.ndarray, q1: np.ndarray) -> bool:
        q0, q1 = np.asarray(q0, np.float64), np.asarray(q1, np.float64)
        n = sample_count(q0, q1, self.max_step_rad)
        s = bisection_order(n) / n
        chunk = JOINT_PATH_SAMPLES  # coarse to fine, in chunks: a blocked one stops early
        for k in range(0, n, chunk):
            qs = q0 + s[k : k + chunk, None] * (q1 - q0)
            self.configs_checked += len(qs)
            if not self._free(self.spheres(qs)):
                return False
        return True


class BatchFK:
    """Forward kinematics of many configurations at once, in numpy, from the pinocchio model
    (the FR3's joints all turn about their local z): ``fk(qs)`` maps each frame name to its
    (K, 4, 4) ``T_base_frame``. Checked against pinocchio on construction."""

    def __init__(self, kinematics: FR3Kinematics, frames: list[str]):
        model = kinematics.model
        for j in range(1, model.njoints):
            if model.joints[j].shortname() != "JointModelRZ":
                raise ValueError(f"joint {model.names[j]} does not turn about z")
        # M · Rz(q) = cos q · (M P) + sin q · (M Q) + M R, with M the joint's placement
        P, Q, R = np.diag([1.0, 1.0, 0, 0]), np.zeros((4, 4)), np.diag([0, 0, 1.0, 1.0])
        Q[0, 1], Q[1, 0] = -1.0, 1.0
        self._joints = []
        for j in range(1, model.njoints):
            M = model.jointPlacements[j].homogeneous
            self._joints.append((M @ P, M @ Q, M @ R))
        self._frames = {}
        for name in frames:
            f = model.frames[model.getFrameId(name)]
            self._frames[name] = (f.parentJoint, f.placement.homogeneous)
        poses = {**kinematics.link_poses(Q_HOME), "tcp": kinematics.fk(Q_HOME)}
        mine = self(Q_HOME[None])
        if not all(np.allclose(mine[n][0], poses[n], atol=1e-9) for n in frames):
            raise ValueError("the batched FK disagrees with pinocchio's")

    def __call__(self, qs: np.ndarray) -> dict[str, np.ndarray]:
        c, s = np.cos(qs)[:, :, None, None], np.sin(qs)[:, :, None, None]
        T = None
        per_joint = []
        for j, (MP, MQ, MR) in enumerate(self._joints):
            local = c[:, j] * MP + s[:, j] * MQ + MR
            T = local if T is None else T @ local
            per_joint.append(T)
        return {n: per_joint[j - 1] @ P for n, (j, P) in self._frames.items()}


def bisection_order(n: int) -> np.ndarray:
    """1 … n, coarse to fine: n first, then the middle, the quarters, … (each once)."""
    order, seen, step = [n], {n}, n
    while step > 1:
        step = max(step // 2, 1)
        for k in range(step, n, step):
            if k not in seen:
                seen.add(k)
                order.append(k)
    return np.array(order, dtype=np.float64)


def sample_count(q0: np.ndarray, q1: np.ndarray, max_step_rad: float) -> int:
    """Samples of ``q0 → q1`` (``q0`` excluded): a multiple of the keep-out check's
    :data:`JOINT_PATH_SAMPLES`, so its samples are among them, and no joint moving more than
    ``max_step_rad`` between two."""
    step = float(np.max(np.abs(np.asarray(q1) - np.asarray(q0))))
    per = int(np.ceil(step / (JOINT_PATH_SAMPLES * max_step_rad))) if step > 0 else 1
    return JOINT_PATH_SAMPLES * max(per, 1)
