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
- ``shape_fit``: the model the points justify (sphere of the nominal radius, sphere of a free
  radius in the variety's range, or ellipsoid with the variety's prior), points off the fruit's
  visible side set aside; its G carries a covariance (``localisation.shapefit``).

Many observations at once: :func:`locate_batch` takes an
:class:`~localisation.batch.ObservationBatch` and answers each row as ``locate`` answers it
alone; the geometric methods but the sphere fits compute over the whole batch as numpy arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from localisation.batch import ObservationBatch
from localisation.observation import CAMERAS, Observation, check_observation
from localisation.shapefit import FitOptions, ShapeFit, VarietyPrior, fit_shape
from localisation.spherefit import fit_sphere


@dataclass(frozen=True)
class Located:
    g: np.ndarray  # (3,) metres, base frame
    method: str
    covariance: np.ndarray | None = None  # (3, 3) m², base frame, where the method has one
    size: float | None = None  # m: the fruit's largest semi-axis, where the method fitted it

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


@dataclass(frozen=True, eq=False)
class BatchResult:
    """A localiser's answer to an :class:`ObservationBatch`: row ``i`` is ``self[i]``."""

    method: str
    g: np.ndarray  # (N, 3) metres, base frame; NaN in the rows not located
    reasons: dict[int, str]  # row → why it was not located
    # (N, 3, 3) m², base frame, NaN in the rows without one; None: the method gives none
    covariance: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.g)

    def __getitem__(self, i: int) -> Result:
        why = self.reasons.get(i)
        if why is not None:
            return NotLocated(why, self.method)
        return Located(self.g[i], self.method, self.covariance_of(i))

    def covariance_of(self, i: int) -> np.ndarray | None:
        """Row ``i``'s covariance, or None where it has none."""
        cov = None if self.covariance is None else self.covariance[i]
        return None if cov is None or np.isnan(cov).any() else cov

    def results(self) -> list[Result]:
        return [self[i] for i in range(len(self))]


SMALL_BATCH = 1  # rows: one observation alone is quicker through locate than through arrays


def locate_batch(localiser: Localiser, batch: ObservationBatch) -> BatchResult:
    """``localiser`` over every row of ``batch``: its own ``locate_batch`` where it has one
    and the batch is over :data:`SMALL_BATCH` rows, else row by row."""
    batched = getattr(localiser, "locate_batch", None)
    if batched is None or len(batch) <= SMALL_BATCH:
        return locate_each(localiser, batch)
    return batched(batch)


def locate_each(localiser: Localiser, batch: ObservationBatch) -> BatchResult:
    """``localiser.locate`` on each row in turn."""
    return batch_result(localiser, batch, np.full((len(batch), 3), np.nan), None, "")


def batch_result(
    localiser: Localiser,
    batch: ObservationBatch,
    g: np.ndarray,
    suspects: np.ndarray | None,
    not_finite: str,
) -> BatchResult:
    """The batch's answer from ``g`` computed over all rows: the ``suspects`` rows (all, when
    None) located one by one with ``localiser.locate``, any other row whose G is not finite
    refused with ``not_finite``."""
    g = np.array(g, dtype=np.float64)
    n = len(batch)
    if suspects is None:
        suspects = np.ones(n, dtype=bool)
    reasons = {int(i): not_finite for i in np.flatnonzero(~suspects & ~np.isfinite(g).all(axis=1))}
    cov = None
    for i in np.flatnonzero(suspects).tolist():
        r = localiser.locate(batch.row(i))
        if isinstance(r, Located):
            g[i] = r.g
            if r.covariance is not None:
                if cov is None:
                    cov = np.full((n, 3, 3), np.nan)
                cov[i] = r.covariance
        else:
            reasons[i] = r.reason
    g[list(reasons)] = np.nan
    return BatchResult(localiser.name, g, dict(sorted(reasons.items())), cov)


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

    def locate_batch(self, batch: ObservationBatch) -> BatchResult:
        """:meth:`locate` on every row, computed over all rows at once where the method can."""
        with np.errstate(all="ignore"):  # rows that give NaN are refused, by locate
            g = self._estimate_batch(batch)
            if g is None:
                return locate_each(self, batch)
            suspects = batch.suspects(self.cameras)
        return batch_result(self, batch, g, suspects, "the estimate is not finite")

    def _estimate(self, obs: Observation) -> np.ndarray | str:
        raise NotImplementedError

    def _estimate_batch(self, batch: ObservationBatch) -> np.ndarray | None:
        """(N, 3): :meth:`_estimate` of each row, as the same elementwise arithmetic; None
        where the method has no array form."""
        return None


class EyeInHand(GeometricLocaliser):
    name = "eye_in_hand"
    cameras = ("eih",)

    def _estimate(self, obs: Observation) -> np.ndarray | str:
        look_z = obs.optical_axis("eih")[2]
        return np.asarray(obs.c_eih) + obs.radius * np.array(
            [0.0, 0.0, 1.0 if look_z >= 0 else -1.0]
        )

    def _estimate_batch(self, batch: ObservationBatch) -> np.ndarray | None:
        step = np.zeros((len(batch), 3))
        step[:, 2] = np.where(batch.optical_axis("eih")[:, 2] >= 0, 1.0, -1.0)
        return batch.point("eih") + batch.radius[:, None] * step


class EyeInHandRay(GeometricLocaliser):
    name = "eye_in_hand_ray"
    cameras = ("eih",)

    def _estimate(self, obs: Observation) -> np.ndarray | str:
        return np.asarray(obs.c_eih) + obs.radius * obs.ray("eih")

    def _estimate_batch(self, batch: ObservationBatch) -> np.ndarray | None:
        return batch.point("eih") + batch.radius[:, None] * batch.ray("eih")


class Analytical(GeometricLocaliser):
    name = "analytical"

    def _directions(self, obs: Observation | ObservationBatch) -> tuple[np.ndarray, np.ndarray]:
        return obs.optical_axis("fix"), obs.optical_axis("eih")

    def _estimate(self, obs: Observation) -> np.ndarray | str:
        d_fix, d_eih = self._directions(obs)
        m = (np.asarray(obs.c_fix) + np.asarray(obs.c_eih)) / 2
        return m + obs.radius * (d_fix + d_eih) / 2

    def _estimate_batch(self, batch: ObservationBatch) -> np.ndarray | None:
        d_fix, d_eih = self._directions(batch)  # a batch's optical_axis and ray are columns
        m = (batch.point("fix") + batch.point("eih")) / 2
        return m + batch.radius[:, None] * (d_fix + d_eih) / 2


class AnalyticalRay(Analytical):
    name = "analytical_ray"

    def _directions(self, obs: Observation | ObservationBatch) -> tuple[np.ndarray, np.ndarray]:
        return obs.ray("fix"), obs.ray("eih")


class SphereFit(GeometricLocaliser):
    """Robust sphere fit to both clouds (either alone when the other is empty).

    The loss is soft-L1 with a 2 mm scale (residuals beyond ~2 mm count linearly), minimised by
    iteratively reweighted Gauss–Newton (``localisation.spherefit``) from ``analytical_ray``. A
    close fruit fills ten thousand depth pixels; the fit uses at most ``max_points`` of them,
    evenly spaced through the clouds, which moves G by under 0.12 mm on the collected data set
    and keeps the fit near a fifth of a millisecond (it runs for every fruit in every
    perception cycle).
    """

    name = "sphere_fit"
    free_radius = False
    min_points = 30
    max_points = 2000
    scale = 0.002  # m

    def _estimate(self, obs: Observation) -> np.ndarray | str:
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


class SphereFitFree(SphereFit):
    name = "sphere_fit_free"
    free_radius = True


class ShapeFitLocaliser(GeometricLocaliser):
    """:func:`localisation.shapefit.fit_shape` on both clouds, each with its own camera's
    position (from its calibrated pose), from ``analytical_ray``; the prior is the variety's
    nominal radius with :class:`VarietyPrior`'s spreads. ``Located.covariance`` is the 3×3
    covariance of G; :meth:`fit` gives the whole fit (model, axes, arc, points)."""

    name = "shape_fit"
    options = FitOptions()

    def fit(self, obs: Observation) -> ShapeFit | str:
        return self.fit_views([obs])

    def fit_views(self, views: Sequence[Observation]) -> ShapeFit | str:
        """One fit of the fruit as several arm-camera views saw it (the harvest loop's, in
        order), with the fixed camera's cloud of the last: each cloud with its own camera's
        position. The analytical start is the last view's."""
        for obs in views:
            why = check_observation(obs, self.cameras)
            if why is not None:
                return why
        obs = views[-1]
        start = AnalyticalRay()._estimate(obs)
        clouds = [(obs.cloud("fix"), obs.pose("fix")[:3, 3])]
        clouds += [(o.cloud("eih"), o.pose("eih")[:3, 3]) for o in views]
        fit = fit_shape(clouds, start, VarietyPrior(obs.radius), self.options)
        if isinstance(fit, str):
            return fit
        if not np.isfinite(fit.centre).all() or not np.isfinite(fit.covariance).all():
            return "the estimate is not finite"
        if np.linalg.norm(fit.centre - start) > 3 * obs.radius:
            return "shape fit moved more than three radii from the analytical estimate"
        return fit

    def locate(self, obs: Observation) -> Result:
        return self.locate_views([obs])

    def locate_views(self, views: Sequence[Observation]) -> Result:
        """G from every view at once (:meth:`fit_views`)."""
        fit = self.fit_views(views)
        if isinstance(fit, str):
            return NotLocated(fit, self.name)
        return Located(fit.centre, self.name, fit.covariance, float(np.max(fit.axes)))

    def _estimate(self, obs: Observation) -> np.ndarray | str:
        fit = self.fit(obs)
        return fit if isinstance(fit, str) else fit.centre


GEOMETRIC: dict[str, type[GeometricLocaliser]] = {
    cls.name: cls
    for cls in (
        EyeInHand,
        EyeInHandRay,
        Analytical,
        AnalyticalRay,
        SphereFit,
        SphereFitFree,
        ShapeFitLocaliser,
    )
}
