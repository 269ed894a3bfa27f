"""The D415 noise model: depth RMS against Intel's formula, stereo occlusion holes, range
limits, quantisation, colour noise and seeding."""

import numpy as np
import pytest
from scipy.stats import norm

from localisation.types import Intrinsics
from robot.cameras.noise import D415Noise, add_color_noise, depth_rms, occlusion_mask

VGA = Intrinsics.from_fov(640, 480, 42.0)  # colour VFOV of a D415, fx ≈ 625 px
HD = Intrinsics(1280, 720, 940.0, 940.0, 639.5, 359.5)  # facts.md: f ≈ 940 px at 1280×720
GREY = np.full((VGA.height, VGA.width, 3), 128, np.uint8)
Q = 0.001  # m, depth quantum


def wall(z: float, intr: Intrinsics = VGA) -> np.ndarray:
    return np.full((intr.height, intr.width), z, np.float32)


def quantised_rms(sigma: float, q: float = Q) -> float:
    """Exact RMS of round(n / q)·q for n ~ N(0, σ²) (true depth on the quantisation grid)."""
    k = np.arange(-200, 201)
    p = norm.cdf((k + 0.5) * q / sigma) - norm.cdf((k - 0.5) * q / sigma)
    return float(np.sqrt(np.sum(p * (k * q) ** 2)))


@pytest.mark.parametrize(
    ("z", "mm", "last_digit"), [(0.5, 0.39, 0.01), (1.0, 1.55, 0.01), (2.0, 6.2, 0.1)]
)
def test_depth_rms_reproduces_the_datasheet_figures(z, mm, last_digit):
    # facts.md quotes them rounded to the digit shown
    assert depth_rms(z, HD) * 1000 == pytest.approx(mm, abs=last_digit / 2)
    assert depth_rms(z, 940.0) == depth_rms(z, HD)


def test_depth_rms_is_higher_at_lower_resolution_and_vectorised():
    z = np.array([0.5, 1.0, 2.0])
    assert np.all(depth_rms(z, VGA) > depth_rms(z, HD))
    assert depth_rms(z, VGA).shape == (3,)


@pytest.mark.parametrize("z", [0.5, 1.0, 2.0])
def test_flat_wall_noise_matches_the_formula(z):
    noise = D415Noise(edge_dropout=0.0)
    depth, _ = noise.apply(wall(z), GREY, VGA, noise.rng())
    assert depth.dtype == np.float32 and np.all(np.isfinite(depth)) and np.all(depth >= 0)
    valid = depth > 0
    assert valid.all()  # a flat wall in range has no holes
    err = depth[valid].astype(np.float64) - z
    sigma = depth_rms(z, VGA)
    expected = np.hypot(sigma, Q / np.sqrt(12))  # quantisation in quadrature
    assert err.std() == pytest.approx(expected, rel=0.15)
    assert err.std() == pytest.approx(quantised_rms(sigma), rel=0.02)  # and the exact figure
    assert abs(err.mean()) < 5 * expected / np.sqrt(err.size) + 1e-6
    assert np.allclose(depth / Q, np.rint(depth / Q), atol=1e-3)  # on the 1 mm grid


@pytest.mark.parametrize("z", [0.5, 1.0, 2.0])
def test_bias_is_a_fraction_of_range(z):
    noise = D415Noise(bias_fraction=0.01, edge_dropout=0.0)
    depth, _ = noise.apply(wall(z), GREY, VGA, noise.rng())
    err = depth.astype(np.float64) - z
    assert err.mean() == pytest.approx(
        0.01 * z, abs=5 * depth_rms(z, VGA) / np.sqrt(err.size) + 1e-5
    )


def test_range_limits_and_missing_depth_give_zero():
    noise = D415Noise()
    min_z = noise.min_z_for(VGA)
    assert 0.28 < min_z < 0.31  # 0.28 m at fx = 585 px, scaled to fx ≈ 625 px
    assert noise.min_z_for(HD) == pytest.approx(0.45, abs=0.005)  # the datasheet's HD min-Z
    assert D415Noise(min_z_fx=None).min_z_for(HD) == 0.28
    for z in (0.1, 0.27, min_z - 0.005, 3.2):
        depth, _ = noise.apply(wall(z), GREY, VGA, noise.rng())
        assert not depth.any(), z
    z = wall(1.0)
    z[:100] = 0.0
    z[100:110] = np.nan
    z[110:120] = -1.0
    z[120:130] = np.inf
    depth, _ = noise.apply(z, GREY, VGA, noise.rng())
    assert not depth[:130].any()
    assert np.all(np.isfinite(depth)) and depth.min() >= 0


def test_noise_never_goes_negative_near_zero_range():
    noise = D415Noise(subpixel=50.0, min_z=0.0, edge_dropout=0.0)  # absurd noise at 1 cm
    depth, _ = noise.apply(wall(0.01), GREY, VGA, noise.rng())
    assert np.all(np.isfinite(depth)) and depth.min() >= 0


def box_scene(dropout: float = 0.0, holes: bool = True):
    """A box at 0.6 m (rows 150–349, columns 250–399) in front of a wall at 1.5 m."""
    z = wall(1.5)
    z[150:350, 250:400] = 0.6
    noise = D415Noise(edge_dropout=dropout, silhouette_holes=holes)
    depth, _ = noise.apply(z, GREY, VGA, noise.rng())
    return depth


def test_occlusion_band_on_the_left_of_the_box_only():
    band = VGA.fx * 0.055 * (1 / 0.6 - 1 / 1.5)  # ≈ 34.4 px
    depth = box_scene()
    for row in depth[150:350]:
        left = np.flatnonzero(row[:250] == 0)
        assert abs(len(left) - band) <= 1
        assert left.max() == 249 and np.all(np.diff(left) == 1)  # one band, touching the box
        assert not np.any(row[250:] == 0)  # box and the wall right of it are whole
    assert depth[:150].all() and depth[350:].all()  # no holes above or below (horizontal baseline)


def test_occlusion_mask_is_the_whole_story_without_dropout():
    z = wall(1.5)
    z[150:350, 250:400] = 0.6
    mask = occlusion_mask(z, VGA.fx, 0.055)
    assert np.array_equal(mask, box_scene() == 0)
    assert np.all(box_scene(holes=False) > 0)


def test_edge_dropout_is_sparse_and_only_at_depth_edges():
    depth = box_scene(dropout=0.15)
    holes = depth == 0
    band = box_scene() == 0
    assert np.all(holes[band])  # the occlusion band is still there
    extra = holes & ~band
    rows, cols = np.nonzero(extra)
    on_edge = np.isin(cols, [249, 250, 399, 400]) & (rows >= 149) & (rows <= 350) | np.isin(
        rows, [149, 150, 349, 350]
    ) & (cols >= 215) & (cols <= 400)
    assert on_edge.all()
    right = holes[150:350, 399:401]
    assert 0.05 < right.mean() < 0.3  # ~15 % of the right-edge pixels, not a band


def test_color_noise_has_the_requested_std_and_stays_in_range():
    noise = D415Noise(color_sigma=2.0)
    _, color = noise.apply(wall(1.0), GREY, VGA, noise.rng())
    err = color.astype(np.float64) - 128
    assert color.dtype == np.uint8 and color.shape == GREY.shape
    assert err.std() == pytest.approx(2.0, rel=0.05)
    assert abs(err.mean()) < 0.01
    rng = np.random.default_rng(1)
    extremes = np.zeros_like(GREY)
    extremes[::2] = 255
    out = add_color_noise(extremes, 5.0, rng)  # clipped, not wrapped
    assert out[::2].min() > 200 and out[1::2].max() < 50
    assert np.array_equal(add_color_noise(GREY, 0.0, rng), GREY)


def test_same_seed_same_output_different_seed_differs():
    z = wall(1.5)
    z[150:350, 250:400] = 0.6
    z_before, c_before = z.copy(), GREY.copy()
    a = D415Noise(seed=3)
    d1, c1 = a.apply(z, GREY, VGA, a.rng())
    d2, c2 = D415Noise(seed=3).apply(z, GREY, VGA, D415Noise(seed=3).rng())
    d3, c3 = D415Noise(seed=4).apply(z, GREY, VGA, D415Noise(seed=4).rng())
    assert np.array_equal(d1, d2) and np.array_equal(c1, c2)
    assert not np.array_equal(d1, d3) and not np.array_equal(c1, c3)
    assert np.array_equal(z, z_before) and np.array_equal(GREY, c_before)  # inputs untouched
    rng = a.rng()
    assert not np.array_equal(a.apply(z, GREY, VGA, rng)[0], a.apply(z, GREY, VGA, rng)[0])


def test_bad_parameters_and_inputs_are_refused():
    with pytest.raises(ValueError, match="subpixel"):
        D415Noise(subpixel=-0.1)
    with pytest.raises(ValueError, match="max_z"):
        D415Noise(min_z=2.0, max_z=1.0)
    with pytest.raises(ValueError, match="edge_dropout"):
        D415Noise(edge_dropout=1.5)
    noise = D415Noise()
    with pytest.raises(ValueError, match="depth_true"):
        noise.apply(wall(1.0, HD), GREY, VGA, noise.rng())
    with pytest.raises(ValueError, match="color"):
        noise.apply(wall(1.0), GREY[..., 0], VGA, noise.rng())
