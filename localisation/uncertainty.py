"""How far a fitted centre can be trusted: its 3×3 covariance, the visible arc, and the
95 % region.

The covariance of a robust least-squares fit is the Gauss–Newton one: with ``J`` the residuals'
Jacobian at the minimum, ``w`` the robust weights and ``σ²`` the weighted residual variance,
the parameters' information is ``JᵀWJ / σ²``; a prior on a shape parameter (the variety's
spread of sizes and shapes) adds its own information ``1/σ_prior²``. The centre's covariance
is the 3×3 block of the inverse (the shape parameters marginalised, so that a fixed radius
that may be wrong widens the centre's region along the view).

Two things the residuals cannot see are added on top: a fruit seen over a small arc has its
centre pinned mostly by the shape it is assumed to have, so the region is widened there
(:func:`arc_inflation`); and every point of one camera shares that camera's calibration error,
which no number of points averages away (``floor``: an isotropic variance added last).

A true centre lies inside the 95 % region when its squared Mahalanobis distance to G is under
:data:`CHI2_3_95`, the 95 % quantile of χ² with 3 degrees of freedom.
"""

from __future__ import annotations

import math

import numpy as np

CHI2_3_95 = 7.814727903251178  # scipy.stats.chi2.ppf(0.95, 3)
FULL_ARC = math.radians(90.0)  # a cap this wide or wider needs no widening


def visible_arc(points: np.ndarray, centre: np.ndarray) -> float:
    """The full angle (radians) of the spherical cap the ``points`` cover as seen from
    ``centre``: for a cap of half-angle θ sampled evenly, the mean unit normal has length
    ``(1 + cos θ)/2``, so θ = acos(2|mean| − 1). 0 for no points, π for the whole sphere."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return 0.0
    d = pts - np.asarray(centre, dtype=np.float64)
    n = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    m = float(np.linalg.norm(n.mean(axis=0)))
    return 2.0 * math.acos(min(1.0, max(-1.0, 2.0 * m - 1.0)))


def arc_inflation(arc: float, full: float = FULL_ARC) -> float:
    """The factor a centre covariance is multiplied by for a fruit seen over ``arc`` radians:
    1 from ``full`` up, ``(full/arc)²`` below it (capped at 100)."""
    if arc >= full:
        return 1.0
    return min(100.0, (full / max(arc, 1e-3)) ** 2)


def fit_covariance(
    jacobian: np.ndarray,
    residuals: np.ndarray,
    weights: np.ndarray,
    prior_sd: np.ndarray | None = None,
) -> np.ndarray:
    """The Gauss–Newton covariance of all parameters, (K, K).

    Args:
        jacobian: (N, K) d residual / d parameter at the minimum, metres per unit.
        residuals: (N,) metres.
        weights: (N,) robust weights in [0, 1] (0 for a rejected point).
        prior_sd: (K,) the prior's standard deviation per parameter, ``inf`` for none.
    """
    J = np.asarray(jacobian, dtype=np.float64)
    e = np.asarray(residuals, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    k = J.shape[1]
    dof = max(float(w.sum()) - k, 1.0)
    sigma2 = max(float(w @ (e * e)) / dof, 1e-12)
    info = (J * w[:, None]).T @ J / sigma2
    if prior_sd is not None:
        info = info + np.diag(1.0 / np.square(np.asarray(prior_sd, dtype=np.float64)))
    try:
        return np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(info)


def centre_covariance(full: np.ndarray, *, arc: float = math.pi, floor: float = 0.0) -> np.ndarray:
    """The centre's 3×3 block of ``full`` (the centre first), widened for a small ``arc``, plus
    ``floor`` (m², isotropic); symmetric."""
    c = np.asarray(full, dtype=np.float64)[:3, :3] * arc_inflation(arc)
    c = (c + c.T) / 2 + floor * np.eye(3)
    return c


def mahalanobis2(error: np.ndarray, covariance: np.ndarray) -> float:
    """``eᵀ Σ⁻¹ e``: inside the 95 % region when under :data:`CHI2_3_95`."""
    e = np.asarray(error, dtype=np.float64).reshape(3)
    return float(e @ np.linalg.solve(np.asarray(covariance, dtype=np.float64), e))


def inside_95(error: np.ndarray, covariance: np.ndarray) -> bool:
    """Whether a centre ``error`` (G − truth) away lies inside the 95 % region."""
    return mahalanobis2(error, covariance) <= CHI2_3_95


def sd_mm(covariance: np.ndarray) -> float:
    """The region's largest standard deviation, mm (its longest semi-axis over √χ²)."""
    return 1e3 * math.sqrt(max(float(np.linalg.eigvalsh(covariance).max()), 0.0))


def region_95(covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 95 % region's ellipsoid: ``(semi_axes (3,) m, longest first, axes (3, 3))``, the
    columns of ``axes`` the unit directions (a right-handed rotation) of the semi-axes."""
    lam, vec = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order]
    if np.linalg.det(vec) < 0:
        vec[:, 2] = -vec[:, 2]
    return np.sqrt(CHI2_3_95 * np.maximum(lam, 0.0)), vec


def reach_95(covariance: np.ndarray) -> float:
    """The 95 % region's longest semi-axis, m: how far off G the true centre may lie."""
    return float(region_95(covariance)[0][0])
