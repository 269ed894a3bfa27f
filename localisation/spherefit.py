"""The robust sphere fit behind ``sphere_fit`` and ``sphere_fit_free``, compiled with numba.

It runs for every fruit in every perception cycle, on up to 2000 points, six to nine
reweighted Gauss–Newton steps each. In numpy each step is a dozen passes over the points and
as many calls; compiled, a step is one pass that accumulates the normal equations, and the
whole fit runs without the GIL, so the service's other threads go on meanwhile. The math is
in :func:`fit_sphere`'s docstring.

The compiled function is cached on disk beside this file (numba's ``cache=True``): the first
fit after an install compiles it, about a second; later processes load it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# No "nnan"/"ninf": the divergence check needs NaN and infinity to behave.
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}

OK, SINGULAR, DIVERGED, NOT_CONVERGED = range(4)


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

    The radius stays ``radius`` unless ``radius_bounds`` frees it within them (a radius that
    reaches a bound stays there while the steps push past it). Each step is the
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
    P = np.ascontiguousarray(np.asarray(pts, dtype=np.float64).reshape(-1, 3).T)  # (3, N)
    c = np.array(centre, dtype=np.float64).reshape(3)
    free = radius_bounds is not None
    lo, hi = (float(radius_bounds[0]), float(radius_bounds[1])) if free else (0.0, 0.0)
    inv_s2 = 1.0 / (float(scale) * float(scale))
    status, r = _fit(P, c, float(radius), free, lo, hi, inv_s2, float(tol), int(max_iterations))
    if status == SINGULAR:
        return "sphere fit: the points do not determine a sphere"
    if status == DIVERGED:
        return "sphere fit diverged"
    if status == NOT_CONVERGED:
        return f"sphere fit did not converge in {max_iterations} steps"
    return c, r


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _fit(  # pragma: no cover (compiled)
    P: np.ndarray,
    c: np.ndarray,
    r: float,
    free: bool,
    lo: float,
    hi: float,
    inv_s2: float,
    tol: float,
    max_iterations: int,
) -> tuple[int, float]:
    """The fit in place on ``c``; returns ``(status, r)``."""
    k = 4 if free else 3  # the parameters: c, and r when free
    A = np.zeros((4, 4))  # normal matrix
    b = np.zeros(4)  # right-hand side
    step = np.zeros(4)
    last = np.zeros(4)
    last_size = -1.0  # no step of a series yet
    X, Y, Z = P[0], P[1], P[2]
    for _ in range(max_iterations):
        # One pass: the residual e = n − r and its gradient (d/n, −1) weighted by
        # w = 1/√(1 + e²/s²), accumulated as Σ w g gᵀ and −Σ w e g.
        s00 = s01 = s02 = s11 = s12 = s22 = 0.0
        s0 = s1 = s2 = sw = 0.0
        e0 = e1 = e2 = ew = 0.0
        for i in range(X.shape[0]):
            dx, dy, dz = c[0] - X[i], c[1] - Y[i], c[2] - Z[i]
            n2 = dx * dx + dy * dy + dz * dz
            n = math.sqrt(n2)
            e = n - r
            w = 1.0 / math.sqrt(1.0 + e * e * inv_s2)
            wn = w / max(n, 1e-12)  # w/n: the gradient is d/n
            q = wn / max(n, 1e-12)
            s00 += q * dx * dx
            s01 += q * dx * dy
            s02 += q * dx * dz
            s11 += q * dy * dy
            s12 += q * dy * dz
            s22 += q * dz * dz
            s0 += wn * dx
            s1 += wn * dy
            s2 += wn * dz
            sw += w
            we = wn * e
            e0 += we * dx
            e1 += we * dy
            e2 += we * dz
            ew += w * e
        A[0, 0], A[0, 1], A[0, 2] = s00, s01, s02
        A[1, 1], A[1, 2], A[2, 2] = s11, s12, s22
        b[0], b[1], b[2] = -e0, -e1, -e2
        if free:  # the r column of the gradient is −1
            A[0, 3], A[1, 3], A[2, 3], A[3, 3] = -s0, -s1, -s2, sw
            b[3] = ew
        if not _cholesky_solve(A, b, k, step):
            return SINGULAR, r
        if free and ((r >= hi and step[3] > 0.0) or (r <= lo and step[3] < 0.0)):
            # the radius is held at a bound it pushes against: the centre's step alone, so that
            # the fit can end there (the full step would never shrink)
            if not _cholesky_solve(A, b, 3, step):
                return SINGULAR, r
            step[3] = 0.0
        size = 0.0
        for j in range(k):
            size += step[j] * step[j]
        size = math.sqrt(size)
        if size < tol:
            for j in range(3):
                c[j] += step[j]
            return OK, (min(max(r + step[3], lo), hi) if free else r)
        extend, last_size = _extension(step, k, size, last, last_size)
        for j in range(3):
            c[j] += extend * step[j]
        if free:
            r = min(max(r + extend * step[3], lo), hi)
        # not math.isfinite: under reassociation numba folds its x − x to 0
        if not abs(c[0] + c[1] + c[2]) < math.inf:
            return DIVERGED, r
    return NOT_CONVERGED, r


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _extension(  # pragma: no cover (compiled)
    step: np.ndarray, k: int, size: float, last: np.ndarray, last_size: float
) -> tuple[float, float]:
    """Aitken's extension of a step ``step[:k]`` of norm ``size``, given the series' last step
    ``last`` (of norm ``last_size``; negative: none yet): ``(factor, last_size)``. When the two
    point the same way and shrink, the factor sums the geometric series they start (and a new
    series begins); else 1, and the step becomes the series' last (``last`` in place)."""
    if last_size > 0.0:
        ratio = size / last_size
        dot = 0.0
        for j in range(k):
            dot += step[j] * last[j]
        if ratio < 0.9 and dot > 0.9 * size * last_size:
            return 1.0 / (1.0 - ratio), -1.0  # a new series after each extension
    for j in range(k):
        last[j] = step[j]
    return 1.0, size


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _cholesky_solve(  # pragma: no cover (compiled)
    A: np.ndarray, b: np.ndarray, k: int, x: np.ndarray
) -> bool:
    """``x[:k]`` solving ``A[:k, :k] x = b[:k]`` (upper triangle of A given); False when A is
    not positive definite (LAPACK ``dposv``'s ``info != 0``)."""
    L = np.zeros((k, k))
    for j in range(k):
        s = A[j, j]
        for m in range(j):
            s -= L[j, m] * L[j, m]
        if s <= 0.0:  # a NaN goes on, and the fit ends as diverged, as LAPACK's did
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, k):
            t = A[j, i]
            for m in range(j):
                t -= L[i, m] * L[j, m]
            L[i, j] = t / L[j, j]
    for i in range(k):  # L y = b
        t = b[i]
        for m in range(i):
            t -= L[i, m] * x[m]
        x[i] = t / L[i, i]
    for i in range(k - 1, -1, -1):  # Lᵀ x = y
        t = x[i]
        for m in range(i + 1, k):
            t -= L[m, i] * x[m]
        x[i] = t / L[i, i]
    return True
