"""The ellipsoid model of :mod:`localisation.shapefit`: its residuals, and its robust fit,
compiled with numba.

The fruit's skin is ``(p − c)ᵀ A (p − c) = 1`` with ``A = (I + S)/r₀²``, S symmetric (six
entries, the diagonal first: :data:`SYM`). A point's residual is Sampson's distance
``e = (dᵀAd − 1) / (2 |Ad|)``, d = p − c: the distance to the surface along its normal, to
first order.

:func:`fit_ellipsoid` runs for every fruit the points show wide enough, in every perception
cycle (``shape_fit`` is one of the service's live methods): reweighted, damped Gauss–Newton,
15–20 steps on up to 2000 points. In numpy a step built the (N, 9) Jacobian and its normal
matrix, about 0.35 ms; compiled, a step is one pass over the points for their weighted
Jacobian rows, then the normal equations' sums over them (about 65 µs on 2000 points), the
steps a third fewer (extrapolated: :func:`_fit`), and the fit runs without the GIL.
:func:`residuals` (numpy) gives the residuals and the whole Jacobian, once per fit, for the
covariance.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from localisation.spherefit import _FAST, _cholesky_solve, _extension

SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # S's six entries, the diagonal first
DAMPING = 1e-6  # relative, on the normal matrix's diagonal
MAX_STEPS = 50
CENTRE_TOL = 1e-7  # m: a step of the centre under this …
SHAPE_TOL = 1e-6  # … and of every entry of S under this ends the fit
MIN_SPREAD = 2e-4  # m: the points' residual spread is never taken below this


def shape_matrix(s: np.ndarray, r0: float) -> np.ndarray:
    """``A = (I + S)/r₀²`` from S's six entries ``s`` (in :data:`SYM`'s order)."""
    S = np.zeros((3, 3))
    for v, (a, b) in zip(s, SYM, strict=True):
        S[a, b] = S[b, a] = v
    return (np.eye(3) + S) / (r0 * r0)


def from_sphere(x: np.ndarray, r0: float) -> np.ndarray:
    """The sphere ``(c, r)`` as the ellipsoid's parameters ``(c, S₀₀, S₁₁, S₂₂, S₀₁, S₀₂,
    S₁₂)``."""
    return np.r_[x[:3], np.full(3, r0 * r0 / (x[3] * x[3]) - 1.0), np.zeros(3)]


def distances(P: np.ndarray, x: np.ndarray, r0: float) -> np.ndarray:
    """Sampson's distance of each point (N,) at ``x``."""
    return _sampson(P, x, r0)[0]


def residuals(P: np.ndarray, x: np.ndarray, r0: float) -> tuple[np.ndarray, np.ndarray]:
    """Sampson's distance of each point (N,) and its Jacobian (N, 9) over ``x``."""
    e, d, Ad, s, m, A = _sampson(P, x, r0)
    J = np.empty((len(P), 9))
    k = (s / (2.0 * m**3))[:, None]  # −de/dm / m
    J[:, :3] = -Ad / m[:, None] + k * (Ad @ A)
    inv_r2 = 1.0 / (r0 * r0)
    for j, (a, b) in enumerate(SYM):
        if a == b:
            ds, dm = d[:, a] * d[:, a], Ad[:, a] * d[:, a]
        else:
            ds, dm = 2.0 * d[:, a] * d[:, b], Ad[:, a] * d[:, b] + Ad[:, b] * d[:, a]
        J[:, 3 + j] = inv_r2 * (ds / (2.0 * m) - k[:, 0] * dm)
    return e, J


def _sampson(P: np.ndarray, x: np.ndarray, r0: float) -> tuple[np.ndarray, ...]:
    """Sampson's distance ``e``, and what its Jacobian is made of: ``d = p − c``, ``A d``,
    ``s = dᵀAd − 1``, ``m = |Ad|`` and ``A``."""
    A = shape_matrix(x[3:], r0)
    d = P - x[:3]
    Ad = d @ A
    s = np.einsum("ij,ij->i", d, Ad) - 1.0
    m = np.maximum(np.linalg.norm(Ad, axis=1), 1e-12)
    return s / (2.0 * m), d, Ad, s, m, A


def fit_ellipsoid(
    P: np.ndarray, c: np.ndarray, r: float, r0: float, s_sd: np.ndarray, scale: float
) -> np.ndarray | None:
    """The ellipsoid from the sphere ``(c, r)`` minimising the points' soft-L1 loss (``scale``
    m) with S drawn towards 0 by a prior of standard deviations ``s_sd`` (6,), as residuals of
    their own: reweighted, damped Gauss–Newton, the points' residuals weighted in the prior's
    units by their spread (MAD) at the start. The parameters, or None when it does not settle
    (a singular step, a non-finite or not positive definite A; then the sphere stands)."""
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    x = from_sphere(np.r_[c, r], r0)
    e = distances(P, x, r0)  # (the Jacobian is the kernel's)
    mad = 1.4826 * float(np.median(np.abs(e - np.median(e))))
    inv_var = 1.0 / max(mad, MIN_SPREAD) ** 2
    prior = 1.0 / np.asarray(s_sd, dtype=np.float64) ** 2
    ok = _fit(np.ascontiguousarray(P.T), x, float(r0), 1.0 / (scale * scale), inv_var, prior)
    return x if ok else None


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _fit(  # pragma: no cover (compiled)
    P: np.ndarray, x: np.ndarray, r0: float, inv_s2: float, inv_var: float, prior: np.ndarray
) -> bool:
    """:func:`fit_ellipsoid`'s steps in place on ``x`` (9,), ``P`` (3, N); False when it does
    not settle. Ends after :data:`MAX_STEPS` steps wherever it is (as the numpy fit did).

    The steps shrink geometrically (by 0.5–0.6 a step on the clouds of a harvest's view). When
    two in a row point the same way, the second is extended by the sum of the series it starts
    (Aitken's extrapolation, as :mod:`localisation.spherefit` does): a third fewer steps. Only
    a plain step under the tolerances ends the fit, so it ends at the same fixed point."""
    n = P.shape[1]
    W = np.empty((9, n))  # each point's Jacobian row, times the square root of its weight
    r = np.empty(n)  # its residual, likewise
    H = np.zeros((9, 9))
    g = np.zeros(9)
    step = np.zeros(9)
    scaled = np.zeros(9)
    last = np.zeros(9)
    last_size = -1.0  # no step of a series yet
    for _ in range(MAX_STEPS):
        _weighted_rows(P, x, r0, inv_s2, inv_var, W, r)
        for a in range(9):
            for b in range(a, 9):
                H[a, b] = _dot(W[a], W[b])
            g[a] = _dot(W[a], r)
            if a >= 3:  # the prior on S (none on the centre)
                H[a, a] += prior[a - 3]
                g[a] += prior[a - 3] * x[a]
            H[a, a] *= 1.0 + DAMPING
            g[a] = -g[a]
        if not _cholesky_solve(H, g, 9, step):
            return False
        big = 0.0
        for a in range(3, 9):
            big = max(big, abs(step[a]))
        if math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2) < CENTRE_TOL and big < SHAPE_TOL:
            for a in range(9):
                x[a] += step[a]
            return abs(np.sum(x)) < math.inf and _positive_definite(x)
        # the series is judged in metres: S's entries times r0 (a semi-axis's change, about)
        size = 0.0
        for a in range(9):
            scaled[a] = step[a] * (r0 if a >= 3 else 1.0)
            size += scaled[a] * scaled[a]
        extend, last_size = _extension(scaled, 9, math.sqrt(size), last, last_size)
        for a in range(9):
            x[a] += extend * step[a]
        if extend != 1.0 and not _positive_definite(x):  # extended too far: the plain step
            for a in range(9):
                x[a] -= (extend - 1.0) * step[a]
        if not abs(np.sum(x)) < math.inf or not _positive_definite(x):
            return False
    return True


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _weighted_rows(  # pragma: no cover (compiled)
    P: np.ndarray,
    x: np.ndarray,
    r0: float,
    inv_s2: float,
    inv_var: float,
    W: np.ndarray,
    r: np.ndarray,
) -> None:
    """Each point's Sampson distance and Jacobian row (as :func:`residuals`), times the square
    root of its soft-L1 weight ``inv_var / √(1 + e²/s²)``, into ``r`` and ``W``'s columns."""
    inv_r2 = 1.0 / (r0 * r0)
    a00, a11, a22 = (1.0 + x[3]) * inv_r2, (1.0 + x[4]) * inv_r2, (1.0 + x[5]) * inv_r2
    a01, a02, a12 = x[6] * inv_r2, x[7] * inv_r2, x[8] * inv_r2
    for i in range(P.shape[1]):
        d0, d1, d2 = P[0, i] - x[0], P[1, i] - x[1], P[2, i] - x[2]
        b0 = a00 * d0 + a01 * d1 + a02 * d2  # A d
        b1 = a01 * d0 + a11 * d1 + a12 * d2
        b2 = a02 * d0 + a12 * d1 + a22 * d2
        s = d0 * b0 + d1 * b1 + d2 * b2 - 1.0
        m = max(math.sqrt(b0 * b0 + b1 * b1 + b2 * b2), 1e-12)
        e = s / (2.0 * m)
        k = s / (2.0 * m * m * m)  # −de/dm / m
        h = 1.0 / (2.0 * m)
        sw = math.sqrt(inv_var / math.sqrt(1.0 + e * e * inv_s2))
        t = sw * inv_r2
        W[0, i] = sw * (-b0 / m + k * (a00 * b0 + a01 * b1 + a02 * b2))  # + k A (A d)
        W[1, i] = sw * (-b1 / m + k * (a01 * b0 + a11 * b1 + a12 * b2))
        W[2, i] = sw * (-b2 / m + k * (a02 * b0 + a12 * b1 + a22 * b2))
        W[3, i] = t * (d0 * d0 * h - k * b0 * d0)
        W[4, i] = t * (d1 * d1 * h - k * b1 * d1)
        W[5, i] = t * (d2 * d2 * h - k * b2 * d2)
        W[6, i] = t * (2.0 * d0 * d1 * h - k * (b0 * d1 + b1 * d0))
        W[7, i] = t * (2.0 * d0 * d2 * h - k * (b0 * d2 + b2 * d0))
        W[8, i] = t * (2.0 * d1 * d2 * h - k * (b1 * d2 + b2 * d1))
        r[i] = sw * e


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _dot(u: np.ndarray, v: np.ndarray) -> float:  # pragma: no cover (compiled)
    t = 0.0
    for i in range(u.shape[0]):
        t += u[i] * v[i]
    return t


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _positive_definite(x: np.ndarray) -> bool:  # pragma: no cover (compiled)
    """I + S positive definite (Sylvester: its leading minors positive)."""
    a00, a11, a22, a01, a02, a12 = 1.0 + x[3], 1.0 + x[4], 1.0 + x[5], x[6], x[7], x[8]
    m2 = a00 * a11 - a01 * a01
    det = (
        a00 * (a11 * a22 - a12 * a12)
        - a01 * (a01 * a22 - a12 * a02)
        + a02 * (a01 * a12 - a11 * a02)
    )
    return a00 > 0.0 and m2 > 0.0 and det > 0.0
