import math

import numpy as np

from localisation import uncertainty as u


def cap(half_angle, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v[v[:, 2] > math.cos(half_angle)]


def test_the_visible_arc_of_a_cap():
    for deg in (40, 90, 140):
        arc = u.visible_arc(cap(math.radians(deg / 2)), np.zeros(3))
        assert abs(math.degrees(arc) - deg) < 4, (deg, math.degrees(arc))
    assert u.visible_arc(np.zeros((0, 3)), np.zeros(3)) == 0.0


def test_a_small_arc_widens_the_region_and_a_wide_one_does_not():
    assert u.arc_inflation(math.radians(120)) == 1.0
    assert u.arc_inflation(math.radians(20)) > u.arc_inflation(math.radians(40)) > 1.0


def test_the_gauss_newton_covariance_of_a_mean_matches_its_spread():
    # residuals e = x − m over n points: the mean's variance is σ²/n
    rng = np.random.default_rng(1)
    x = rng.normal(0, 0.002, 500)
    cov = u.fit_covariance(-np.ones((500, 1)), x - x.mean(), np.ones(500))
    assert abs(cov[0, 0] / (x.var() / 500) - 1) < 0.01
    # a prior adds its information: a tight one dominates
    tight = u.fit_covariance(-np.ones((500, 1)), x - x.mean(), np.ones(500), np.array([1e-6]))
    assert tight[0, 0] < 1.01e-12


def test_inside_the_95_percent_region():
    cov = np.diag([1e-6, 4e-6, 1e-6])  # 1, 2, 1 mm
    assert u.inside_95(np.array([0.0, 0.005, 0.0]), cov)  # 2.5 sd along the long axis
    assert not u.inside_95(np.array([0.005, 0.0, 0.0]), cov)  # 5 sd along a short one
    assert abs(u.sd_mm(cov) - 2.0) < 1e-9
    rng = np.random.default_rng(2)
    L = np.linalg.cholesky(cov)
    share = np.mean([u.inside_95(L @ rng.normal(size=3), cov) for _ in range(4000)])
    assert abs(share - 0.95) < 0.015
    floored = u.centre_covariance(np.zeros((4, 4)), floor=1e-6)
    np.testing.assert_allclose(floored, np.eye(3) * 1e-6)
