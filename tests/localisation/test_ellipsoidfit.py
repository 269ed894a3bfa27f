"""The compiled ellipsoid fit against its numpy definition: the same residuals and Jacobian,
the same fixed point of the reweighted steps, and no fit where the points settle nothing."""

import numpy as np
import pytest

from localisation import ellipsoidfit as ef

R0 = 0.035
SCALE = 0.002
S_SD = np.full(6, 0.2)


def tilted_cap(rng, n=1500, noise=0.0004, outliers=60):
    """Points on the near side of a tilted 40 × 35 × 31 mm ellipsoid, with noise and a few
    points of a leaf in front."""
    axes = np.array([0.040, 0.035, 0.031])
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    centre = np.array([0.5, -0.1, 0.4])
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u = u[u[:, 2] < -0.2]  # the side a camera below-front sees
    pts = centre + (u * axes) @ q.T + rng.normal(scale=noise, size=(len(u), 3))
    leaf = centre + np.array([0.0, 0.0, -0.06]) + rng.normal(scale=0.01, size=(outliers, 3))
    return np.vstack([pts, leaf]), centre


def numpy_fit(P, c, r):
    """The fit as it was written in numpy: reweighted, damped Gauss–Newton, plain steps."""
    x = ef.from_sphere(np.r_[c, r], R0)
    e, _ = ef.residuals(P, x, R0)
    mad = 1.4826 * float(np.median(np.abs(e - np.median(e))))
    inv_var = 1.0 / max(mad, ef.MIN_SPREAD) ** 2
    inv_sd2 = np.r_[np.zeros(3), 1.0 / S_SD**2]
    for _ in range(500):
        e, J = ef.residuals(P, x, R0)
        w = inv_var / np.sqrt(1.0 + (e / SCALE) ** 2)
        H = (J * w[:, None]).T @ J + np.diag(inv_sd2)
        g = J.T @ (w * e) + inv_sd2 * x
        H[np.diag_indices(9)] *= 1.0 + ef.DAMPING
        step = -np.linalg.solve(H, g)
        x = x + step
        if np.linalg.norm(step[:3]) < 1e-9 and np.abs(step[3:]).max() < 1e-8:
            return x
    raise AssertionError("the numpy fit did not settle")


def test_the_jacobian_is_the_residuals_derivative():
    rng = np.random.default_rng(1)
    P, centre = tilted_cap(rng)
    x = np.r_[centre + 0.002, 0.05, -0.04, 0.1, 0.02, -0.03, 0.01]
    _, J = ef.residuals(P, x, R0)
    for j in range(9):
        h = 1e-7 if j < 3 else 1e-6
        dx = np.zeros(9)
        dx[j] = h
        numeric = (ef.residuals(P, x + dx, R0)[0] - ef.residuals(P, x - dx, R0)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, j], numeric, rtol=1e-4, atol=1e-7)


def test_the_weighted_rows_are_the_residuals_times_the_root_of_the_weight():
    rng = np.random.default_rng(2)
    P, centre = tilted_cap(rng)
    x = np.r_[centre - 0.001, 0.03, 0.02, -0.05, 0.01, 0.0, -0.02]
    inv_s2, inv_var = 1.0 / SCALE**2, 3.0e6
    W, r = np.empty((9, len(P))), np.empty(len(P))
    ef._weighted_rows(np.ascontiguousarray(P.T), x, R0, inv_s2, inv_var, W, r)
    e, J = ef.residuals(P, x, R0)
    sw = np.sqrt(inv_var / np.sqrt(1.0 + e * e * inv_s2))
    np.testing.assert_allclose(r, sw * e, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(W, (J * sw[:, None]).T, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("seed", [3, 4, 5, 6])
def test_the_compiled_fit_ends_at_the_numpy_fits_fixed_point(seed):
    rng = np.random.default_rng(seed)
    P, centre = tilted_cap(rng, outliers=0)  # (fit_shape sets a leaf's points aside first)
    start = centre + rng.normal(scale=0.004, size=3)
    x = ef.fit_ellipsoid(P, start, R0, R0, S_SD, SCALE)
    assert x is not None
    reference = numpy_fit(P, start, R0)
    assert np.linalg.norm(x[:3] - reference[:3]) < 1e-7  # m
    assert np.abs(x[3:] - reference[3:]).max() < 1e-5
    # and near the fruit's centre (a cap of a tilted ellipsoid, the prior drawing it round)
    assert np.linalg.norm(x[:3] - centre) < 0.003


def test_points_that_settle_no_ellipsoid_give_none():
    # every point on one line: the normal equations are singular
    P = np.column_stack([np.linspace(-0.03, 0.03, 300), np.zeros(300), np.zeros(300)])
    assert ef.fit_ellipsoid(P, np.array([0.0, 0.0, 0.03]), R0, R0, np.full(6, 1e3), SCALE) is None
