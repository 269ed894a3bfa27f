import numpy as np
import pytest

from localisation import geometry as g
from localisation.surface.points import NoDepthReason, NoSurfacePoint, SurfacePoint, surface_point
from localisation.types import Detection, Intrinsics

K = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)


def sphere_depth(centre_cam, r, background=2.5):
    """Exact depth image of a sphere in front of a wall, and its silhouette's box."""
    v, u = np.mgrid[0:480, 0:640].astype(np.float64)
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    b = rays @ centre_cam
    disc = b * b - (centre_cam @ centre_cam - r * r)
    hit = disc > 0
    t = np.where(hit, b - np.sqrt(np.where(hit, disc, 0)), np.inf)
    depth = np.where(hit, t * rays[..., 2], background).astype(np.float32)
    ys, xs = np.nonzero(hit)
    box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    return depth, Detection(box, 0.9, 0, "orange")


def nearest_surface(centre_cam, r):
    return centre_cam - r * centre_cam / np.linalg.norm(centre_cam)


@pytest.mark.parametrize("c", [[0.0, 0.0, 0.6], [0.12, -0.05, 0.9], [-0.2, 0.1, 1.4]])
def test_surface_point_of_a_sphere_is_its_nearest_point(c):
    c = np.array(c)
    depth, det = sphere_depth(c, 0.035)
    T = g.make_transform(g.rot_y(-np.pi / 3), [0.1, 0.2, 1.0])
    sp = surface_point(det, depth, K, T)
    assert isinstance(sp, SurfacePoint)
    err = np.linalg.norm(sp.p_cam - nearest_surface(c, 0.035))
    assert err < 0.002, f"{err * 1e3:.2f} mm"
    np.testing.assert_allclose(sp.p_base, g.transform_points(T, sp.p_cam))
    np.testing.assert_allclose(np.linalg.norm(sp.ray_base), 1.0)
    # the cloud is the visible cap: every point on the sphere, none from the wall
    cloud_cam = g.transform_points(g.invert(T), sp.cloud_base)
    dist = np.linalg.norm(cloud_cam - c, axis=1)
    assert len(cloud_cam) > 100 and np.abs(dist - 0.035).max() < 1e-3


def test_holes_and_an_occluder_in_front_do_not_bias_the_depth():
    c = np.array([0.0, 0.0, 0.8])
    depth, det = sphere_depth(c, 0.035)
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape) < 0.3
    depth[holes] = 0.0
    x0, y0, x1, y1 = (int(v) for v in det.bbox_xyxy)
    depth[y0 : y0 + (y1 - y0) // 3, x0:x1] = 0.55  # a leaf over the top third
    sp = surface_point(det, depth, K, np.eye(4))
    assert isinstance(sp, SurfacePoint)
    assert abs(sp.depth - (0.8 - 0.035)) < 0.002
    assert (sp.cloud_base[:, 2] > 0.7).all(), "the leaf must not enter the cloud"


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda d: d * 0, NoDepthReason.NO_DEPTH),
        (lambda d: d * 0 + 4.0, NoDepthReason.OUT_OF_RANGE),
        (lambda d: d * 0 + 0.05, NoDepthReason.OUT_OF_RANGE),
    ],
)
def test_missing_or_implausible_depth_is_a_typed_result(edit, reason):
    depth, det = sphere_depth(np.array([0.0, 0.0, 0.8]), 0.035)
    res = surface_point(det, edit(depth).astype(np.float32), K, np.eye(4))
    assert isinstance(res, NoSurfacePoint) and not res
    assert res.reason is reason and res.detail


def test_a_box_too_big_for_a_fruit_is_implausible():
    depth = np.full((480, 640), 2.0, np.float32)
    res = surface_point(Detection((0, 0, 400, 400), 0.9, 0, "orange"), depth, K, np.eye(4))
    assert isinstance(res, NoSurfacePoint) and res.reason is NoDepthReason.IMPLAUSIBLE_SIZE
    res = surface_point(Detection((700, 10, 720, 30), 0.9, 0, "orange"), depth, K, np.eye(4))
    assert isinstance(res, NoSurfacePoint) and res.reason is NoDepthReason.BAD_BOX


def test_depth_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="intrinsics"):
        surface_point(
            Detection((0, 0, 9, 9), 1, 0, "o"), np.ones((10, 10), np.float32), K, np.eye(4)
        )


def test_a_colour_image_unlike_the_depth_or_integer_depth_is_refused():
    det = Detection((300, 200, 340, 240), 1, 0, "o")
    depth = np.full((480, 640), 0.5, np.float32)
    for bad in (np.zeros((240, 320, 3), np.uint8), np.zeros((480, 640, 3), np.float32)):
        with pytest.raises(ValueError, match="color must be uint8"):
            surface_point(det, depth, K, np.eye(4), color=bad)
    with pytest.raises(ValueError, match="float metres"):
        surface_point(det, (depth * 1000).astype(np.uint16), K, np.eye(4))


FRUIT_RGB, LEAF_RGB, BARK_RGB = (242, 115, 13), (41, 107, 31), (92, 64, 41)  # the sim's colours


def test_fruit_colour_is_orange_not_leaf_or_bark():
    from localisation.surface.points import fruit_colour_mask

    shades = [tuple(int(c * k) for c in FRUIT_RGB) for k in (1.0, 0.6, 0.3)]  # lit to shaded
    px = np.array([[*shades, LEAF_RGB, BARK_RGB, (250, 250, 250), (20, 20, 20)]], np.uint8)
    assert fruit_colour_mask(px).tolist() == [[True, True, True, False, False, False, False]]


def test_a_leaf_over_the_box_centre_is_left_out_by_its_colour():
    c = np.array([0.0, 0.0, 0.6])
    depth, det = sphere_depth(c, 0.035)
    color = np.zeros((*depth.shape, 3), np.uint8)
    color[depth < 2.0] = FRUIT_RGB
    x0, y0, x1, y1 = (int(v) for v in det.bbox_xyxy)
    band = slice(y0 + (y1 - y0) // 3, y0 + 2 * (y1 - y0) // 3)  # a leaf across the middle
    depth[band, x0:x1], color[band, x0:x1] = 0.55, LEAF_RGB
    fooled = surface_point(det, depth, K, np.eye(4))
    assert abs(fooled.depth - 0.55) < 1e-3  # by depth alone, the surface is the leaf's
    sp = surface_point(det, depth, K, np.eye(4), color=color)
    assert isinstance(sp, SurfacePoint)
    # the fruit beside the leaf: off the centre, so up to a centimetre behind its front
    assert 0 <= sp.depth - (0.6 - 0.035) < 0.01, sp.depth
    dist = np.linalg.norm(sp.cloud_base - c, axis=1)
    assert len(dist) > 100 and np.abs(dist - 0.035).max() < 1e-3  # only the fruit


def test_the_colour_gate_is_exact_at_its_saturation_threshold():
    from localisation.surface.points import fruit_colour_mask

    # chroma 150 of value 250: saturation exactly 0.6 (a float HSV conversion rounds it below)
    px = np.array([[(250, 217, 100), (250, 218, 101), (200, 88, 80), (200, 89, 81)]], np.uint8)
    assert fruit_colour_mask(px).tolist() == [[True, False, True, False]]


@pytest.mark.parametrize(
    "hue, saturation, value",
    [(50.0, 0.6, 0.08), (40.0, 0.5, 0.2), (33.3, 0.123, 0.05)],  # the last needs 64-bit terms
)
def test_the_colour_gate_is_the_hsv_definition(hue, saturation, value):
    import colorsys

    from localisation.surface.points import SurfaceConfig, fruit_colour_mask

    config = SurfaceConfig(max_hue_deg=hue, min_saturation=saturation, min_value=value)
    rgb = np.random.default_rng(3).integers(0, 256, (20000, 3))
    rgb[::2, 0] = rgb[::2].max(axis=1)  # half of them reddish, near the thresholds
    want, near = [], []
    for r, g_, b in rgb / 255:
        h, s, v = colorsys.rgb_to_hsv(r, g_, b)
        h_deg = h * 360
        want.append(h_deg <= hue and s >= saturation and v >= value and (r >= g_ >= b))
        near.append(min(abs(h_deg - hue), abs(s - saturation) * 100, abs(v - value) * 100) < 1e-6)
    got = fruit_colour_mask(rgb.astype(np.uint8)[None], config)[0]
    far = ~np.array(near)
    assert np.array_equal(got[far], np.array(want)[far])
    assert np.array(want)[far].sum() > 1000  # and many of them are fruit-coloured


def test_a_near_fruit_gives_its_cloud_from_a_pixel_grid_and_its_point_from_every_pixel():
    from localisation.surface.points import SurfaceConfig

    c = np.array([0.0, 0.0, 0.3])  # fills about 20 000 pixels of the box
    depth, det = sphere_depth(c, 0.035)
    full = surface_point(det, depth, K, np.eye(4), SurfaceConfig(max_cloud_points=10**6))
    thin = surface_point(det, depth, K, np.eye(4), SurfaceConfig(max_cloud_points=2500))
    assert len(full.cloud_base) > 4 * 2500 and 1000 < len(thin.cloud_base) <= 2500
    assert thin.depth == full.depth and thin.depth_pixels == full.depth_pixels
    dist = np.linalg.norm(thin.cloud_base - c, axis=1)
    assert np.abs(dist - 0.035).max() < 1e-3  # still only the sphere
    # spread over the whole cap, not one corner of it
    np.testing.assert_allclose(thin.cloud_base.mean(0), full.cloud_base.mean(0), atol=1e-3)
