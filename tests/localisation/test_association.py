import numpy as np

from localisation.association import associate, observation
from localisation.localisers import AnalyticalRay
from localisation.surface.points import SurfacePoint

R = 0.035


def sp(centre, eye):
    ray = (centre - eye) / np.linalg.norm(centre - eye)
    p = centre - R * ray
    return SurfacePoint((0.0, 0.0), 1.0, p, p, ray, np.zeros((0, 3)), 10)


def test_fruit_are_paired_across_cameras_and_singles_stay_single():
    eye_fix, eye_eih = np.array([-0.15, 0, 1.15]), np.array([0.3, 0.0, 0.8])
    centres = [np.array([0.55, y, 0.5]) for y in (-0.16, -0.08, 0.0, 0.08)]
    fix = [sp(c, eye_fix) for c in centres[:3]]  # the fourth is hidden from the fixed camera
    eih = [sp(c, eye_eih) for c in reversed(centres[1:])]  # the first is out of the eih view
    matches = associate(fix, eih, radius=R)
    pairs = {(m.fix, m.eih) for m in matches}
    assert pairs == {(1, 2), (2, 1), (0, None), (None, 0)}


def test_neighbours_beyond_the_gate_are_not_paired():
    eye = np.array([-0.15, 0, 1.15])
    fix = [sp(np.array([0.55, 0.0, 0.5]), eye)]
    eih = [sp(np.array([0.55, 0.09, 0.5]), eye)]
    assert {(m.fix, m.eih) for m in associate(fix, eih)} == {(0, None), (None, 0)}


def test_a_matched_pair_makes_an_observation_the_localisers_accept():
    from localisation import geometry as g

    c = np.array([0.55, 0.02, 0.5])
    eye_fix, eye_eih = np.array([-0.15, 0, 1.15]), np.array([0.3, 0.0, 0.8])
    obs = observation(
        sp(c, eye_fix), sp(c, eye_eih), g.look_at(eye_fix, c), g.look_at(eye_eih, c), radius=R
    )
    np.testing.assert_allclose(AnalyticalRay().locate(obs).g, c, atol=1e-9)
