"""Localisers: an :class:`Observation` of a fruit → its picking point G (the geometric centre).

Every method — the paper's, the learned ones (localisation/learners.py) and ours — is a
:class:`Localiser`, so the service, the benchmark and the harvest loop treat them alike.
``locate`` never raises for bad input: it returns :class:`Located` or :class:`NotLocated` with
the reason.

Methods here (names as used in every output):

- ``eye_in_hand``: the paper's single-camera baseline (Sec. III-A-1, after Hu et al.):
  C_eih plus the radius along the base z axis, in the direction the camera looks (so the
  offset goes into the fruit whether the camera looks down or up at it).
- ``eye_in_hand_ray``: C_eih plus the radius along the viewing ray.
- ``analytical``: the paper's Eq. 3, G = M + r (dir_fix + dir_eih) / 2 with M the midpoint of
  C_fix and C_eih. The paper says dir_* are "rotation vectors obtained from R_fix, R_eih using
  Rodrigues' formula"; a Rodrigues axis-angle vector is not a direction one can step along by a
  radius, so we read dir_* as each camera's optical axis (the rotation's third column) — the
  direction from the surface point into the fruit.
- ``analytical_ray``: Eq. 3 with the rays through the box centres instead of the optical axes.
- ``sphere_fit`` / ``sphere_fit_free``: a robust (soft-L1) least-squares sphere fit to the fused
  point clouds of both cameras, radius fixed at the nominal one or free; started from
  ``analytical_ray``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
from scipy.linalg import lapack

from .observation import CAMERAS, Observation, check_observation


@dataclass(frozen=True)
class Located:
    g: np.ndarray  # (3,) metres, base frame
    method: str

    def __bool__(self) -> bool:
        return True


@dataclass(frozen=True)
class NotLocated:
    reason: str
    method: str

    def __bool__(self) -> bool:
        return False


Result = Located | NotLocated


@runtime_checkable
class Localiser(Protocol):
    name: str

    def locate(self, obs: Observation) -> Result: ...


class GeometricLocaliser:
    """Base of the methods that need no training: validation, then :meth:`_estimate`."""

    name: ClassVar[str]
    cameras: ClassVar[tuple[str, ...]] = CAMERAS

    def locate(self, obs: Observation) -> Result:
        why = check_observation(obs, self.cameras)
        if why is not None:
            return NotLocated(why, self.name)
        g = self._estimate(obs)
        if isinstance(g, str):
            return NotLocated(g, self.name)
        if not np.all(np.isfinite(g)):
            return NotLocated("the estimate is not finite", self.name)
        return Located(np.asarray(g, dtype=np.float64), self.name)

    def _estimate(self, obs: Observation) -> np.ndarray | str:
        raise NotImplementedError


class EyeInHand(GeometricLocaliser):
    name = "eye_in_hand"
    cameras = ("eih",)

    def _estimate(self, obs):
        look_z = obs.optical_axis("eih")[2]
        return np.asarray(obs.c_eih) + obs.radius * np.array(
            [0.0, 0.0, 1.0 if look_z >= 0 else -1.0]
        )


class EyeInHandRay(GeometricLocaliser):
    name = "eye_in_hand_ray"
    cameras = ("eih",)

    def _estimate(self, obs):
        return np.asarray(obs.c_eih) + obs.radius * obs.ray("eih")


class Analytical(GeometricLocaliser):
    name = "analytical"

    def _directions(self, obs) -> tuple[np.ndarray, np.ndarray]:
        return obs.optical_axis("fix"), obs.optical_axis("eih")

    def _estimate(self, obs):
        d_fix, d_eih = self._directions(obs)
        m = (np.asarray(obs.c_fix) + np.asarray(obs.c_eih)) / 2
        return m + obs.radius * (d_fix + d_eih) / 2


class AnalyticalRay(Analytical):
    name = "analytical_ray"

    def _directions(self, obs):
        return obs.ray("fix"), obs.ray("eih")


class SphereFit(GeometricLocaliser):
    """Robust sphere fit to both clouds (either alone when the other is empty).

    The loss is soft-L1 with a 2 mm scale (residuals beyond ~2 mm count linearly), minimised by
    iteratively reweighted Gauss–Newton (:func:`fit_sphere`) from ``analytical_ray``. A close
    fruit fills ten thousand depth pixels; the fit uses at most ``max_points`` of them, evenly
    spaced through the clouds, which moves G by under 0.12 mm on the collected data set and
    keeps the fit near a millisecond (it runs for every fruit in every perception cycle).
    """

    name = "sphere_fit"
    free_radius = False
    min_points = 30
    max_points = 2000
    scale = 0.002  # m

    def _estimate(self, obs):
        pts = obs.fused_cloud(self.max_points)
        if len(pts) < self.min_points:
            return f"only {len(pts)} cloud points; a sphere fit needs {self.min_points}"
        start = AnalyticalRay()._estimate(obs)
        r0 = obs.radius
        bounds = (0.3 * r0, 3.0 * r0) if self.free_radius else None
        fit = fit_sphere(pts, start, r0, radius_bounds=bounds, scale=self.scale)
        if isinstance(fit, str):
            return fit
        g = fit[0]
        if np.linalg.norm(g - start) > 3 * r0:
            return "sphere fit moved more than three radii from the analytical estimate"
        return g


def fit_sphere(
    pts: np.ndarray,
    centre: np.ndarray,
    radius: float,
    *,
    radius_bounds: tuple[float, float] | None = None,
    scale: float = 0.002,
    tol: float = 1e-5,
    max_iterations: int = 100,
) -> tuple[np.ndarray, float] | str:
    """The sphere minimising ``Σ ρ(|p − c| − r)``, soft-L1 ``ρ(e) = 2 s² (√(1 + e²/s²) − 1)``.

    The radius stays ``radius`` unless ``radius_bounds`` frees it within them. Each step is the
    Gauss–Newton step of the residuals weighted by ``ρ'/(2e) = 1/√(1 + e²/s²)``; a fixed point
    is a stationary point of the loss, the minimum scipy's ``least_squares(loss="soft_l1")``
    finds (within 1.3 µm of it on the collected data set at ``tol`` 1e-6, a few times faster).
    Stops when a step is under ``tol`` metres. Returns ``(centre, radius)``, or why there is
    none.

    These reweighted steps shrink geometrically, by a ratio near 0.6 on a near fruit's clouds,
    along one direction. When two steps in a row point the same way, the second is extended
    by the sum of the series it starts (Aitken's extrapolation): a third fewer steps there, and
    closer to the minimum. Only a plain step under ``tol`` ends the fit, so what it returns is
    the same fixed point.
    """
    P = np.ascontiguousarray(np.asarray(pts, dtype=np.float64).T)  # (3, N): long inner loops
    c = np.array(centre, dtype=np.float64)
    r = float(radius)
    free = radius_bounds is not None
    k = 4 if free else 3  # the parameters: c, and r when free
    # The residual's gradient rows are (c − p)/n for c and −1 for r (n = |c − p|). Scaled by n
    # they are the rows of B: c − p, then n when free, then e·n for the right-hand side; so
    # one product B (w/n²) Bᵀ gives the normal matrix and the right-hand side without
    # normalising the 3 × N differences, with the r row and column's sign to flip.
    B = np.empty((k + 1, P.shape[1]))
    d, e = B[:3], B[k]
    n2, n, q = (np.empty(P.shape[1]) for _ in range(3))
    inv_s2 = 1.0 / (scale * scale)
    last = None
    for _ in range(max_iterations):
        np.subtract(c[:, None], P, out=d)
        np.einsum("ij,ij->j", d, d, out=n2)
        np.sqrt(n2, out=n)
        np.maximum(n2, 1e-24, out=n2)  # a point at the centre: its column of B is 0
        np.subtract(n, r, out=e)
        # q = w/n², the weight w = 1/√(1 + e²/s²)
        np.multiply(e, e, out=q)
        q *= inv_s2
        q += 1.0
        np.sqrt(q, out=q)
        q *= n2
        np.divide(1.0, q, out=q)
        e *= n
        if free:
            B[3] = n
        M = (B * q) @ B.T
        if free:
            M[3] *= -1.0
            M[:, 3] *= -1.0
        _, step, info = lapack.dposv(M[:k, :k], -M[:k, k])  # Cholesky: 3 µs, not 8
        if info != 0:
            return "sphere fit: the points do not determine a sphere"
        size = math.sqrt(step @ step)
        if size < tol:
            return c + step[:3], _bounded(r + float(step[k - 1]), radius_bounds) if free else r
        extend = 1.0
        if last is not None:
            ratio = size / last[1]
            if ratio < 0.9 and step @ last[0] > 0.9 * size * last[1]:
                extend = 1.0 / (1.0 - ratio)
        last = None if extend != 1.0 else (step, size)  # a new series after each extension
        c += extend * step[:3]
        if free:
            r = _bounded(r + extend * float(step[3]), radius_bounds)
        if not math.isfinite(c.sum()):
            return "sphere fit diverged"
    return f"sphere fit did not converge in {max_iterations} steps"


def _bounded(x: float, bounds: tuple[float, float]) -> float:
    return min(max(x, bounds[0]), bounds[1])


class SphereFitFree(SphereFit):
    name = "sphere_fit_free"
    free_radius = True


GEOMETRIC: dict[str, type[GeometricLocaliser]] = {
    cls.name: cls
    for cls in (EyeInHand, EyeInHandRay, Analytical, AnalyticalRay, SphereFit, SphereFitFree)
}
