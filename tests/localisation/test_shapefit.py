"""The shape-aware fit on synthetic clouds: the model the points justify, the points it sets
aside, and how often its 95 % region holds the true centre."""

import math

import numpy as np
import pytest

from localisation import geometry as g
from localisation import uncertainty as u
from localisation.evaluation import evaluate
from localisation.localisers import GEOMETRIC, Located, NotLocated
from localisation.observation import Observation
from localisation.shapefit import FitOptions, VarietyPrior, fit_shape

R0 = 0.035
CAMS = (np.array([0.15, 0.0, 0.5]), np.array([0.45, 0.05, 1.0]))  # 75° apart, as the cell's
EXACT = FitOptions(floor=0.0)  # synthetic cameras are placed exactly


def rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def view(rng, c, axes, rot, cam, half_arc, n=700, noise=0.0005):
    """Points of the ellipsoid ``(c, axes, rot)`` within ``half_arc`` of the direction to
    ``cam``, with depth noise along each point's ray."""
    v = rng.normal(size=(n * 10, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    p = c + (v * axes) @ rot.T
    d = (p - c) / np.linalg.norm(p - c, axis=1, keepdims=True)
    to = (cam - c) / np.linalg.norm(cam - c)
    p = p[d @ to > math.cos(half_arc)][:n]
    ray = (p - cam) / np.linalg.norm(p - cam, axis=1, keepdims=True)
    return p + ray * rng.normal(0, noise, (len(p), 1))


def fruit(rng, shape, half_arc_deg=70.0, cams=CAMS, radius=None):
    """A fruit of the variety (radius ~ R0 ± 5 %, each axis ± 20 % for an ellipsoid), its
    clouds as ``cams`` see it, and a start a few mm off."""
    c = np.array([0.55, 0.0, 0.5]) + rng.normal(0, 0.02, 3)
    r = radius if radius is not None else R0 * (1 + rng.normal(0, 0.05))
    axes, rot = np.full(3, r), np.eye(3)
    if shape == "ellipsoid":
        axes, rot = r * (1 + rng.uniform(-0.2, 0.2, 3)), rotation(rng)
    clouds = [(view(rng, c, axes, rot, cam, math.radians(half_arc_deg)), cam) for cam in cams]
    return c, clouds, c + rng.normal(0, 0.004, 3)


def test_a_sphere_of_another_size_gets_the_free_radius_and_its_centre():
    rng = np.random.default_rng(0)
    c, clouds, start = fruit(rng, "sphere", radius=0.9 * R0)
    fit = fit_shape(clouds, start, VarietyPrior(R0), EXACT)
    assert fit.model == "sphere_free"
    assert abs(fit.radius - 0.9 * R0) < 2e-4
    assert np.linalg.norm(fit.centre - c) < 2e-4


def test_an_ellipsoid_is_fitted_as_one_and_a_sphere_is_not():
    rng = np.random.default_rng(1)
    models = {"sphere": [], "ellipsoid": []}
    errors = []
    for _ in range(20):
        for shape in models:
            c, clouds, start = fruit(rng, shape)
            fit = fit_shape(clouds, start, VarietyPrior(R0), EXACT)
            models[shape].append(fit.model)
            if shape == "ellipsoid":
                errors.append(np.linalg.norm(fit.centre - c))
    assert models["sphere"].count("ellipsoid") <= 1, models
    assert models["ellipsoid"].count("ellipsoid") >= 18, models
    assert np.mean(errors) < 0.5e-3


def test_a_40_degree_arc_keeps_the_nominal_sphere_and_a_wide_region():
    rng = np.random.default_rng(2)
    wide, narrow = [], []
    for _ in range(10):
        _c, clouds, start = fruit(rng, "ellipsoid", half_arc_deg=20.0, cams=CAMS[:1])
        fit = fit_shape(clouds, start, VarietyPrior(R0), EXACT)
        assert fit.model == "sphere" and set(fit.scores) == {"sphere"}  # nothing else tried
        assert math.radians(25) < fit.arc < math.radians(60)  # 40° of a sphere, about
        narrow.append(u.sd_mm(fit.covariance))
        _c, clouds, start = fruit(rng, "ellipsoid")
        wide.append(u.sd_mm(fit_shape(clouds, start, VarietyPrior(R0), EXACT).covariance))
    # over 40° the shape is the prior's, several mm of it; seen widely, a fraction of a mm
    assert np.median(narrow) > 2.0 > 0.5 > np.median(wide)


def test_leaves_in_front_and_points_behind_the_limb_are_set_aside():
    rng = np.random.default_rng(3)
    c, clouds, start = fruit(rng, "sphere", radius=R0)
    (p, cam), other = clouds
    k = len(p) // 5
    leaves = p[:k] + (cam - p[:k]) * rng.uniform(0.05, 0.3, (k, 1))  # between it and the camera
    back = c - (p[k : 2 * k] - c)  # the far side: no camera sees it through the fruit
    noisy = [(np.vstack([p, leaves, back]), cam), other]
    fit = fit_shape(noisy, start, VarietyPrior(R0), EXACT)
    assert fit.rejected >= 2 * k
    assert np.linalg.norm(fit.centre - c) < 2e-4
    plain = fit_shape(clouds, start, VarietyPrior(R0), EXACT)
    assert fit.rejected > plain.rejected + 2 * k - 10


def test_too_few_points_is_a_reason_not_a_number():
    rng = np.random.default_rng(4)
    _c, clouds, start = fruit(rng, "sphere")
    few = [(p[:10], cam) for p, cam in clouds]
    assert isinstance(fit_shape(few, start, VarietyPrior(R0)), str)


@pytest.mark.parametrize("shape", ["sphere", "ellipsoid"])
def test_the_95_percent_region_holds_90_to_98_percent_of_true_centres(shape):
    rng = np.random.default_rng(5)
    inside = []
    for i in range(150):
        arc, cams = (20.0, CAMS[:1]) if i % 5 == 0 else (70.0, CAMS)  # a fifth seen narrowly
        c, clouds, start = fruit(rng, shape, half_arc_deg=arc, cams=cams)
        fit = fit_shape(clouds, start, VarietyPrior(R0), EXACT)
        inside.append(u.inside_95(fit.centre - c, fit.covariance))
    assert 0.90 <= np.mean(inside) <= 0.98, np.mean(inside)


def observation(rng, shape):
    c, clouds, _ = fruit(rng, shape)
    poses = [g.look_at(cam, c) for _, cam in clouds]
    s = [c - R0 * T[:3, 2] for T in poses]
    return Observation(
        s[0], s[1], poses[0], poses[1], cloud_fix=clouds[0][0], cloud_eih=clouds[1][0], radius=R0
    ), c


def test_the_localiser_carries_a_covariance_and_evaluate_scores_its_coverage():
    rng = np.random.default_rng(6)
    obs, truth = zip(*(observation(rng, "ellipsoid") for _ in range(12)), strict=True)
    res = GEOMETRIC["shape_fit"]().locate(obs[0])
    assert isinstance(res, Located) and res.covariance.shape == (3, 3)
    assert np.all(np.linalg.eigvalsh(res.covariance) > 0)
    assert np.linalg.norm(res.g - truth[0]) < 1e-3
    fit = GEOMETRIC["shape_fit"]().fit(obs[0])
    assert res.size == pytest.approx(float(np.max(fit.axes)))  # the width the hand opens to
    assert GEOMETRIC["sphere_fit"]().locate(obs[0]).size is None  # (it fits no size)
    out = evaluate(list(obs), np.array(truth), methods=["shape_fit", "sphere_fit"], splits=3)
    m = out["methods"]
    assert 0.0 <= m["shape_fit"]["coverage_95"] <= 1.0 and "coverage_95" not in m["sphere_fit"]
    assert m["shape_fit"]["med_mm"] < m["sphere_fit"]["med_mm"]
    empty = Observation(obs[0].c_fix, obs[0].c_eih, obs[0].T_base_fix, obs[0].T_base_eih)
    assert isinstance(GEOMETRIC["shape_fit"]().locate(empty), NotLocated)


def test_a_second_arm_view_fitted_with_the_first_narrows_the_region():
    """A fruit both cameras see from nearly the same side, over a narrow arc: the arm camera's
    second view, from another side, fitted together with the first, pins the centre down
    where the first cannot (cameras placed exactly: no floor)."""
    rng = np.random.default_rng(8)
    c = np.array([0.55, 0.0, 0.5])
    cam_fix, eih_1, eih_2 = CAMS[0], np.array([0.15, 0.1, 0.55]), np.array([0.5, -0.45, 0.55])
    cams = {"fix": cam_fix, "a": eih_1, "b": eih_2}
    cloud = {
        k: view(rng, c, np.full(3, R0), np.eye(3), p, math.radians(30), 300)
        for k, p in cams.items()
    }

    def seen(key):
        T_fix, T_eih = g.look_at(cam_fix, c), g.look_at(cams[key], c)
        s_fix, s_eih = c - R0 * T_fix[:3, 2], c - R0 * T_eih[:3, 2]
        return Observation(
            s_fix, s_eih, T_fix, T_eih, cloud_fix=cloud["fix"], cloud_eih=cloud[key], radius=R0
        )

    shape_fit = GEOMETRIC["shape_fit"]()
    shape_fit.options = EXACT
    one, both = shape_fit.locate(seen("a")), shape_fit.locate_views([seen("a"), seen("b")])
    assert isinstance(one, Located) and isinstance(both, Located)
    assert u.reach_95(both.covariance) < 0.7 * u.reach_95(one.covariance)
    assert np.linalg.norm(both.g - c) < 1e-3
    assert shape_fit.fit_views([seen("a")]).centre.tolist() == one.g.tolist()
