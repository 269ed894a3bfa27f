import numpy as np
import pytest

from localisation import geometry as g
from localisation.localisers import GEOMETRIC, Located, NotLocated
from tests.fixtures.observations import EYE_EIH, EYE_FIX, G, R, cap, make_obs


@pytest.mark.parametrize(
    "name", ["eye_in_hand_ray", "analytical", "analytical_ray", "sphere_fit", "sphere_fit_free"]
)
def test_exact_geometry_gives_the_centre(name):
    res = GEOMETRIC[name]().locate(make_obs())
    assert isinstance(res, Located) and res.method == name
    np.testing.assert_allclose(res.g, G, atol=2e-4)


def test_eye_in_hand_steps_the_radius_along_z_into_the_fruit():
    obs = make_obs()
    res = GEOMETRIC["eye_in_hand"]().locate(obs)
    # the eye-in-hand camera looks down at the fruit, so the offset goes down
    np.testing.assert_allclose(res.g, obs.c_eih + [0, 0, -R])


def test_sphere_fit_is_robust_to_noise_and_outliers():
    rng = np.random.default_rng(3)
    obs = make_obs(rng, noise=0.002)
    outliers = G + rng.uniform(-0.1, 0.1, (60, 3))
    obs = make_obs(rng, noise=0.002, cloud_eih=np.vstack([obs.cloud_eih, outliers]))
    # a free radius trades off against the centre on partial caps, so it is looser
    for name, tol in (("sphere_fit", 0.0015), ("sphere_fit_free", 0.005)):
        res = GEOMETRIC[name]().locate(obs)
        assert np.linalg.norm(res.g - G) < tol, (name, np.linalg.norm(res.g - G))


def test_the_paper_reading_of_eq3_with_optical_axes():
    # With the box-centre rays off the optical axes, only analytical_ray stays exact.
    T_fix = g.look_at(EYE_FIX, G + [0.0, 0.12, 0.05])  # fruit off-centre in the image
    ray = (G - EYE_FIX) / np.linalg.norm(G - EYE_FIX)
    obs = make_obs(T_base_fix=T_fix, c_fix=G - R * ray, ray_fix=ray)
    a = GEOMETRIC["analytical"]().locate(obs).g
    b = GEOMETRIC["analytical_ray"]().locate(obs).g
    assert np.linalg.norm(b - G) < 1e-9 < np.linalg.norm(a - G)


FIXED_ONLY = ("missing fixed camera", "not a rigid pose")  # single-camera methods do not care
BAD = {
    "missing fixed camera": (dict(c_fix=None), "no surface point from the fixed camera"),
    "missing eih camera": (dict(c_eih=None, T_base_eih=None), "eye-in-hand"),
    "NaN coordinates": (dict(c_eih=np.array([np.nan, 0.0, 0.5])), "finite"),
    "point behind a camera": (dict(c_eih=EYE_EIH + (EYE_EIH - G)), "behind the eye-in-hand"),
    "not a rigid pose": (dict(T_base_fix=np.full((4, 4), 2.0)), "rigid"),
    "absurd radius": (dict(radius=-1.0), "radius"),
}


@pytest.mark.parametrize("case", list(BAD))
@pytest.mark.parametrize("name", list(GEOMETRIC))
def test_every_localiser_refuses_bad_input(name, case):
    fields, message = BAD[case]
    res = GEOMETRIC[name]().locate(make_obs(**fields))
    if case in FIXED_ONLY and name.startswith("eye_in_hand"):
        assert isinstance(res, Located)
        return
    assert isinstance(res, NotLocated), res
    assert message in res.reason


@pytest.mark.parametrize("free", [False, True])
def test_the_sphere_fit_finds_scipys_soft_l1_minimum(free):
    from scipy.optimize import least_squares

    from localisation.spherefit import fit_sphere

    rng = np.random.default_rng(5)
    obs = make_obs(rng, noise=0.002)
    pts = np.vstack([obs.cloud_fix, obs.cloud_eih, G + rng.uniform(-0.08, 0.08, (80, 3))])
    start = G + [0.006, -0.004, 0.008]
    bounds = (0.3 * R, 3 * R) if free else None

    def residuals(x):
        return np.linalg.norm(pts - x[:3], axis=1) - (x[3] if free else R)

    x0 = np.append(start, R) if free else start
    lo_hi = ([-np.inf] * 3 + [bounds[0]], [np.inf] * 3 + [bounds[1]]) if free else (-np.inf, np.inf)
    ref = least_squares(residuals, x0, loss="soft_l1", f_scale=0.002, bounds=lo_hi, xtol=1e-12)
    centre, radius = fit_sphere(pts, start, R, radius_bounds=bounds, tol=1e-9)
    np.testing.assert_allclose(centre, ref.x[:3], atol=1e-6)
    assert abs(radius - (ref.x[3] if free else R)) < 1e-6


def test_the_sphere_fit_thins_a_dense_cloud_without_moving_g():
    rng = np.random.default_rng(6)
    cloud = cap(g.look_at(EYE_EIH, G), G, R, 12000, rng, 0.002)
    dense = make_obs(rng, noise=0.002, cloud_eih=cloud)
    fit = GEOMETRIC["sphere_fit"]()
    assert len(dense.cloud_eih) > 5 * fit.max_points
    thinned = fit.locate(dense).g
    fit.max_points = 10**6
    np.testing.assert_allclose(thinned, fit.locate(dense).g, atol=3e-4)


def test_the_sphere_fit_from_far_off_reaches_the_same_minimum_as_from_near():
    # a near fruit's two caps and background behind it: the reweighted steps shrink slowly
    # from a start 15 mm off, and the extrapolated steps must land on the same fixed point
    from scipy.optimize import least_squares

    from localisation.spherefit import fit_sphere

    rng = np.random.default_rng(8)
    obs = make_obs(rng, noise=0.0015)
    behind = G + [0.0, 0.0, 0.05] + rng.normal(0, 0.01, (300, 3))
    pts = np.vstack([obs.cloud_fix, obs.cloud_eih, behind])
    ref = least_squares(
        lambda x: np.linalg.norm(pts - x, axis=1) - R, G, loss="soft_l1", f_scale=0.002, xtol=1e-12
    ).x
    for offset in ([0.015, 0.0, 0.0], [0.0, -0.01, 0.011], [0.002, 0.001, 0.0]):
        centre, _ = fit_sphere(pts, G + offset, R, tol=1e-9)
        np.testing.assert_allclose(centre, ref, atol=1e-6)
        centre, _ = fit_sphere(pts, G + offset, R)  # the default tolerance: within 0.05 mm
        assert np.linalg.norm(centre - ref) < 5e-5


def test_both_sphere_fits_share_one_fused_cloud():
    rng = np.random.default_rng(9)
    obs = make_obs(rng, noise=0.001, cloud_eih=cap(g.look_at(EYE_EIH, G), G, R, 3000, rng))
    pts = obs.fused_cloud(2000)
    assert len(pts) == 2000 and obs.fused_cloud(2000) is pts  # computed once
    every = np.vstack([obs.cloud_fix, obs.cloud_eih])
    np.testing.assert_array_equal(pts[[0, -1]], every[[0, -1]])  # spread over both clouds
    np.testing.assert_array_equal(obs.fused_cloud(10**6), every)
    for name in ("sphere_fit", "sphere_fit_free"):
        assert GEOMETRIC[name]().locate(obs)


def test_points_that_do_not_determine_a_sphere_are_refused():
    from localisation.spherefit import fit_sphere

    same = np.tile(G + [0, 0, -R], (50, 1))  # one point, fifty times
    assert "do not determine a sphere" in fit_sphere(same, G, R, radius_bounds=(0.01, 0.1))


def test_a_fit_that_diverges_or_runs_out_of_steps_says_so_and_bounds_hold_the_radius():
    from localisation.spherefit import fit_sphere

    rng = np.random.default_rng(10)
    pts = np.vstack([make_obs(rng, noise=0.001).cloud_fix, make_obs(rng).cloud_eih])
    bad = pts.copy()
    bad[3] = np.nan  # a NaN point poisons every sum
    assert fit_sphere(bad, G + 0.005, R) == "sphere fit diverged"
    assert (
        fit_sphere(pts, G + 0.01, R, max_iterations=1) == "sphere fit did not converge in 1 steps"
    )
    # the points lie on a sphere of radius R; a radius held to at most 0.8 R stops there
    _, radius = fit_sphere(pts, G + 0.005, R, radius_bounds=(0.5 * R, 0.8 * R))
    assert radius == pytest.approx(0.8 * R)
    _, radius = fit_sphere(pts, G + 0.005, 0.9 * R, radius_bounds=(0.5 * R, 2 * R))
    assert radius == pytest.approx(R, abs=5e-4)
