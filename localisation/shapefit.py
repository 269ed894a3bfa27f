"""A fruit's centre from its partial clouds by the shape the data can justify, with a covariance.

Three models of the fruit, from the fewest parameters up:

- ``sphere``: the variety's nominal radius, the centre free (3 parameters);
- ``sphere_free``: the radius free within the variety's range (4);
- ``ellipsoid``: ``(p − c)ᵀ A (p − c) = 1`` with ``A = (I + S)/r₀²``, S symmetric (9), the six
  entries of S drawn towards 0 by the variety's spread of sizes and shapes (a prior, so that a
  few noisy points cannot bend it far). No axis is assumed: S holds the tilt.

The spheres are fitted by the robust kernel of :mod:`localisation.spherefit`; the ellipsoid
(:mod:`localisation.ellipsoidfit`) by reweighted, damped Gauss–Newton on Sampson's distance
``e = (dᵀAd − 1) / (2 |Ad|)``, d = p − c (the distance to the surface along its normal, to
first order), soft-L1 weighted as the sphere is.

Before any model is compared, points that cannot be the fruit's visible skin are set aside: a
point whose outward normal turns away from its own camera (behind the limb, seen through a
leaf's edge), and a point far off the sphere (a leaf or a neighbour in front, the background
behind) by a robust (MAD) cut. Each point is tested against the camera that saw it, each cloud
already in the base frame through that camera's calibrated pose.

The model is chosen by a Bayesian information criterion on the weighted residuals with the
points' count capped (neighbouring depth pixels are not independent, so the count of points
overstates the evidence), plus the prior's penalty; the models with more parameters are only
tried when the points cover a wide enough arc of the fruit (a 40° cap fits an ellipsoid to
noise). The chosen fit's covariance is :mod:`localisation.uncertainty`'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from localisation import uncertainty as u
from localisation.ellipsoidfit import fit_ellipsoid, from_sphere, residuals, shape_matrix
from localisation.spherefit import fit_sphere

MODELS = ("sphere", "sphere_free", "ellipsoid")


@dataclass(frozen=True)
class VarietyPrior:
    """What a grower knows of the variety: the nominal radius and how much fruit differ.

    The spreads are relative to ``radius``: ``size_sd`` of a fruit's mean radius, ``shape_sd``
    of each semi-axis around that mean, and the range the radius is held in when free. The
    defaults suit citrus of one grade (oranges, mandarins, grapefruit: within ±30 %).
    """

    radius: float
    size_sd: float = 0.10
    shape_sd: float = 0.12
    radius_range: tuple[float, float] = (0.7, 1.35)

    @property
    def bounds(self) -> tuple[float, float]:
        return self.radius * self.radius_range[0], self.radius * self.radius_range[1]

    def s_sd(self) -> np.ndarray:
        """The prior's standard deviation of S's six entries (``A = (I+S)/r₀²``): a relative
        change δ of a semi-axis changes ``1/a²`` by −2δ; rotated at random, the diagonal
        takes 3/5 of the axes' variance and each off-diagonal entry 1/5."""
        diag = 2.0 * math.hypot(self.size_sd, math.sqrt(0.6) * self.shape_sd)
        off = 2.0 * math.sqrt(0.2) * self.shape_sd
        return np.array([diag] * 3 + [off] * 3)


@dataclass(frozen=True)
class FitOptions:
    """Knobs of :func:`fit_shape` (SI units)."""

    scale: float = 0.002  # m, the soft-L1 scale (the sphere fits' own)
    max_points: int = 2000
    min_points: int = 30
    outlier_sigmas: float = 3.0  # robust σ (MAD) beyond which a point is set aside
    min_cut: float = 0.0015  # m: never cut nearer the surface than this
    facing: float = -0.1  # cos(normal, towards the camera) under which a point is behind
    arc_free: float = math.radians(60.0)  # the radius is freed from this visible arc up
    arc_ellipsoid: float = math.radians(80.0)  # the ellipsoid is tried from this arc up
    min_points_ellipsoid: int = 200
    evidence_cap: int = 400  # points counted as independent evidence, at most
    # m², isotropic, added to every covariance: what the points cannot show, each camera's
    # placement error shared by all its points, and the mocap's own 0.2 mm the truth carries.
    # 0.25 mm a side: in 0.05 mm steps, the first that puts 90-98 % of the true centres inside
    # the 95 % region of the data set it was set on (default scenario, seed 0, calibrated on
    # 2026-12-18 with frames exposed at rest: 93.8 %; 0.20 mm gives 89.6 %, 0.30 mm 100 %). It
    # was 0.35 mm while the hand-eye calibration was 1.35 mm off (frames taken as the arm
    # settled).
    floor: float = 0.00025**2


@dataclass(frozen=True)
class ShapeFit:
    """The chosen fit: centre (3,), covariance (3, 3) m², model, mean radius and semi-axes
    (m), the visible arc (rad), points used and set aside, and every tried model's score."""

    centre: np.ndarray
    covariance: np.ndarray
    model: str
    radius: float
    axes: np.ndarray
    arc: float
    points: int
    rejected: int
    scores: dict[str, float] = field(default_factory=dict)


def gather(
    clouds: Sequence[tuple[np.ndarray, np.ndarray]], max_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Every camera's cloud stacked, with the position of the camera that saw each point:
    ``(points (N, 3), origins (N, 3))``; at most ``max_points``, evenly through the stack."""
    pts = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p, _ in clouds]
    org = [
        np.broadcast_to(np.asarray(o, dtype=np.float64), p.shape)
        for p, (_, o) in zip(pts, clouds, strict=True)
    ]
    P = np.vstack(pts) if pts else np.zeros((0, 3))
    Org = np.vstack(org) if org else np.zeros((0, 3))
    if len(P) > max_points:
        keep = np.linspace(0, len(P) - 1, max_points).round().astype(int)
        P, Org = P[keep], Org[keep]
    return P, Org


def fit_shape(
    clouds: Sequence[tuple[np.ndarray, np.ndarray]],
    start: np.ndarray,
    prior: VarietyPrior,
    options: FitOptions = FitOptions(),
) -> ShapeFit | str:
    """The centre of the fruit whose skin the ``clouds`` (each ``(points (N, 3), camera
    position (3,))``, base frame) show, from ``start``; or why there is none."""
    o = options
    P, Org = gather(clouds, o.max_points)
    if len(P) < o.min_points:
        return f"only {len(P)} cloud points; a shape fit needs {o.min_points}"
    fit = fit_sphere(P, start, prior.radius, scale=o.scale)
    if isinstance(fit, str):
        return fit
    c, r = fit
    keep = np.ones(len(P), dtype=bool)
    for _ in range(2):  # set aside what cannot be the visible skin, refit, once more
        keep = _plausible(P, Org, c, r, o)
        if keep.sum() < o.min_points:
            return f"only {int(keep.sum())} cloud points on the fruit's visible side"
        fit = fit_sphere(P[keep], c, r, radius_bounds=prior.bounds, scale=o.scale)
        if isinstance(fit, str):
            return fit
        c, r = fit
    Pin = P[keep]
    arc = u.visible_arc(Pin, c)
    cap = min(float(len(Pin)), float(o.evidence_cap))
    fits: dict[str, tuple[np.ndarray, ...]] = {}
    scores: dict[str, float] = {}

    def consider(name: str, x: np.ndarray, k: int, penalty: float) -> None:
        e, J, sd = _model(name, Pin, x, prior)
        w = _weights(e, o.scale)
        var = max(float(w @ (e * e)) / max(float(w.sum()), 1.0), 1e-14)
        scores[name] = cap * math.log(var) + k * math.log(cap) + penalty
        fits[name] = (x, J, e, w, sd)

    sphere = fit_sphere(Pin, c, prior.radius, scale=o.scale)
    if isinstance(sphere, str):
        return sphere
    consider("sphere", np.r_[sphere[0], prior.radius], 3, 0.0)
    if arc >= o.arc_free:
        consider(
            "sphere_free",
            np.r_[c, r],
            4,
            ((r - prior.radius) / (prior.size_sd * prior.radius)) ** 2,
        )
    if arc >= o.arc_ellipsoid and len(Pin) >= o.min_points_ellipsoid:
        ell = fit_ellipsoid(Pin, c, r, prior.radius, prior.s_sd(), o.scale)
        if ell is not None:
            consider("ellipsoid", ell, 9, float(np.sum((ell[3:] / prior.s_sd()) ** 2)))
    model = min(scores, key=scores.__getitem__)
    x, J, e, w, sd = fits[model]
    if "ellipsoid" not in scores:
        # The points could not tell a sphere from an ellipsoid (too small an arc, too few): the
        # centre's region is that of the variety's full shape model at the chosen sphere, the
        # prior on the shape being what bounds it.
        e, J, sd = _model("ellipsoid", Pin, from_sphere(x, prior.radius), prior)
        w = _weights(e, o.scale)
    cov = u.centre_covariance(u.fit_covariance(J, e, w, sd), arc=arc, floor=o.floor)
    axes = _axes(model, x, prior)
    return ShapeFit(
        centre=x[:3].copy(),
        covariance=cov,
        model=model,
        radius=float(np.mean(axes)),
        axes=axes,
        arc=arc,
        points=len(Pin),
        rejected=len(P) - len(Pin),
        scores=scores,
    )


def _plausible(
    P: np.ndarray, Org: np.ndarray, c: np.ndarray, r: float, o: FitOptions
) -> np.ndarray:
    """Points that can be the sphere ``(c, r)``'s skin as their cameras see it: facing their
    camera, and within the robust residual cut."""
    d = P - c
    n = np.linalg.norm(d, axis=1)
    e = n - r
    towards = Org - P
    cos = np.einsum("ij,ij->i", d, towards) / np.maximum(n * np.linalg.norm(towards, axis=1), 1e-12)
    mad = 1.4826 * float(np.median(np.abs(e - np.median(e))))
    cut = max(o.outlier_sigmas * mad, o.min_cut)
    return (cos > o.facing) & (np.abs(e) < cut)


def _weights(e: np.ndarray, scale: float) -> np.ndarray:
    """The soft-L1 weights ``1/√(1 + e²/s²)`` (the sphere kernel's)."""
    return 1.0 / np.sqrt(1.0 + (e / scale) ** 2)


def _model(
    name: str, P: np.ndarray, x: np.ndarray, prior: VarietyPrior
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (N,), Jacobian (N, K) over every parameter, and the prior's standard
    deviation per parameter (``inf`` for the centre) of model ``name`` at ``x``. The fixed
    sphere's radius is a parameter here too, held by its prior alone: the centre's covariance
    then carries what a wrong nominal radius would do."""
    if name == "ellipsoid":
        e, J = residuals(P, x, prior.radius)
        return e, J, np.r_[np.full(3, np.inf), prior.s_sd()]
    d = P - x[:3]
    n = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
    J = np.column_stack([-d / n[:, None], -np.ones(len(P))])
    sd = prior.size_sd * prior.radius
    return n - x[3], J, np.r_[np.full(3, np.inf), sd]


def _axes(model: str, x: np.ndarray, prior: VarietyPrior) -> np.ndarray:
    """Semi-axes, m, largest first."""
    if model != "ellipsoid":
        return np.full(3, float(x[3]))
    lam = np.linalg.eigvalsh(shape_matrix(x[3:], prior.radius))
    return np.sort(1.0 / np.sqrt(lam))[::-1]
