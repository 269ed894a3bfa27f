"""Which detection in the fixed camera is which in the eye-in-hand camera.

Each surface point is moved one radius along its viewing ray — a rough centre estimate, the
same for both cameras when they see the same fruit — and the two sets are matched by the
Hungarian method on the distance between those centres, gated so that fruit seen by only one
camera stay unmatched rather than being paired with a neighbour.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from localisation.observation import DEFAULT_RADIUS, Observation
from localisation.surface.points import SurfacePoint


@dataclass(frozen=True)
class Match:
    """Indices into the fixed and eye-in-hand lists (None when seen by one camera only) and
    the distance between their rough centres, metres."""

    fix: int | None
    eih: int | None
    distance: float | None = None


def rough_centre(sp: SurfacePoint, radius: float) -> np.ndarray:
    return sp.p_base + radius * sp.ray_base


def associate(
    fix: Sequence[SurfacePoint],
    eih: Sequence[SurfacePoint],
    *,
    radius: float = DEFAULT_RADIUS,
    gate: float = 0.04,
) -> list[Match]:
    """Pair surface points of the same fruit; every input appears in exactly one match."""
    matches: list[Match] = []
    used_fix: set[int] = set()
    used_eih: set[int] = set()
    if fix and eih:
        a = np.array([rough_centre(s, radius) for s in fix])
        b = np.array([rough_centre(s, radius) for s in eih])
        cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, 1e3))
        for i, j in zip(rows, cols, strict=True):
            if cost[i, j] <= gate:
                matches.append(Match(int(i), int(j), float(cost[i, j])))
                used_fix.add(int(i))
                used_eih.add(int(j))
    matches += [Match(i, None) for i in range(len(fix)) if i not in used_fix]
    matches += [Match(None, j) for j in range(len(eih)) if j not in used_eih]
    return matches


def observation(
    sp_fix: SurfacePoint | None,
    sp_eih: SurfacePoint | None,
    T_base_fix: np.ndarray | None,
    T_base_eih: np.ndarray | None,
    *,
    radius: float = DEFAULT_RADIUS,
    fruit_id: int | None = None,
) -> Observation:
    """The :class:`Observation` of one matched fruit (either side may be missing)."""
    return Observation(
        c_fix=None if sp_fix is None else sp_fix.p_base,
        c_eih=None if sp_eih is None else sp_eih.p_base,
        T_base_fix=T_base_fix,
        T_base_eih=T_base_eih,
        ray_fix=None if sp_fix is None else sp_fix.ray_base,
        ray_eih=None if sp_eih is None else sp_eih.ray_base,
        cloud_fix=None if sp_fix is None else sp_fix.cloud_base,
        cloud_eih=None if sp_eih is None else sp_eih.cloud_base,
        radius=radius,
        fruit_id=fruit_id,
    )
