"""Re-expressing observations under other extrinsics is exact and invertible."""

import numpy as np

from localisation import geometry as g
from localisation.dataset import with_extrinsics
from tests.fixtures.service import random_observation


def test_reexpressed_points_follow_the_cameras_and_round_trip():
    rng = np.random.default_rng(3)
    obs = random_observation(rng, clouds=True)
    T_flange = g.make_transform(g.rot_z(0.1), [0.05, -0.05, 0.03])
    dT_fix = g.make_transform(g.rotvec_to_matrix([0.0, 0.01, 0.0]), [0.004, 0.0, -0.002])
    dT_eih = g.make_transform(g.rotvec_to_matrix([0.005, 0.0, 0.0]), [0.0, 0.0015, 0.0])
    new_fix, new_flange = obs.T_base_fix @ dT_fix, T_flange @ dT_eih
    moved = with_extrinsics(obs, obs.T_base_fix, new_fix, T_flange, new_flange)
    assert np.allclose(moved.T_base_fix, new_fix)
    # the fixed camera's point keeps its camera-frame coordinates
    p_cam = g.transform_points(g.invert(obs.T_base_fix), obs.c_fix)
    assert np.allclose(g.transform_points(g.invert(moved.T_base_fix), moved.c_fix), p_cam)
    back = with_extrinsics(moved, new_fix, obs.T_base_fix, new_flange, T_flange)
    for name in ("c_fix", "c_eih", "ray_fix", "ray_eih", "T_base_eih", "cloud_fix", "cloud_eih"):
        assert np.allclose(getattr(back, name), getattr(obs, name), atol=1e-12), name
