import subprocess
import sys

import numpy as np
import pytest

from localisation import geometry as g
from robot.sim.scenario import ScenarioError, load_scenario, shipped_scenarios
from robot.sim.world import generate_world, nominal_extrinsics, true_extrinsics


def write(tmp_path, text: str):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("name", shipped_scenarios())
def test_shipped_scenarios_load_and_place_fruit(name):
    sc = load_scenario(name)
    world = generate_world(sc)
    assert len(world.fruits) == sc.fruit.count
    for f in world.fruits:
        assert np.all(f.radii > 0) and f.mass > 0
        assert np.all(f.centre >= np.array(sc.fruit.region_min) - 1e-12)
        assert np.all(f.centre <= np.array(sc.fruit.region_max) + 1e-12)
        assert f.stem_anchor[2] > f.centre[2] + f.radii.min()
    for a in world.fruits:
        for b in world.fruits:
            if a.id < b.id:
                gap = np.linalg.norm(a.centre - b.centre) - a.radii.max() - b.radii.max()
                assert gap >= sc.fruit.min_gap - 1e-9


def test_world_is_deterministic_in_the_seed():
    a = generate_world(load_scenario("default", seed=3))
    b = generate_world(load_scenario("default", seed=3))
    c = generate_world(load_scenario("default", seed=4))
    np.testing.assert_array_equal([f.centre for f in a.fruits], [f.centre for f in b.fruits])
    assert not np.allclose([f.centre for f in a.fruits], [f.centre for f in c.fruits])


def test_calibration_error_has_the_stated_size():
    sc = load_scenario("default")
    (T_fix, T_eih), (T_fix_true, T_eih_true) = nominal_extrinsics(sc), true_extrinsics(sc)
    err = sc.calibration_error
    dt = np.linalg.norm(g.invert(T_fix) @ T_fix_true @ [0, 0, 0, 1] - [0, 0, 0, 1])
    assert dt * 1e3 == pytest.approx(err.fixed_translation_mm, abs=1e-9)
    assert np.degrees(g.rotation_error(T_fix, T_fix_true)) == pytest.approx(err.fixed_rotation_deg)
    assert np.degrees(g.rotation_error(T_eih, T_eih_true)) == pytest.approx(err.eih_rotation_deg)


def test_fixed_camera_is_mounted_as_in_the_paper():
    T_fix, _ = nominal_extrinsics(load_scenario("default"))
    axis = T_fix[:3, 2]  # optical axis in the base frame
    # R_y(−60°) of a camera looking down: forward (+x) and 30° below the horizon.
    np.testing.assert_allclose(
        axis, [np.cos(np.radians(30)), 0, -np.sin(np.radians(30))], atol=1e-12
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[fruit]\ncolour_name = 'orange'\n", r"fruit\.colour_name: unknown key"),
        ("[fruit]\nradius_mean = -0.03\n", r"fruit\.radius_mean: Input should be greater than 0"),
        (
            "[fruit]\nregion_min = [1.2, 0.0, 0.4]\nregion_max = [1.3, 0.1, 0.5]\n",
            r"fruit\.region: corner .* beyond the FR3's reach",
        ),
        ("seed = 'abc'\n", r"seed: Input should be a valid integer"),
        ("[tree\n", "not valid TOML"),
    ],
)
def test_bad_scenarios_are_refused_naming_the_field(tmp_path, text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write(tmp_path, text))


def test_sim_refuses_a_bad_scenario_at_start(tmp_path):
    path = write(tmp_path, "[fruit]\nradius_mean = -0.03\n")
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "sim", "--scenario", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert "fruit.radius_mean" in out.stdout


def test_unknown_scenario_name_lists_shipped_ones():
    with pytest.raises(ScenarioError, match=r"shipped: .*default"):
        load_scenario("no-such-scenario")


def test_the_nominal_radius_is_the_varietys_mean():
    from robot.sim.scenario import load_scenario

    assert load_scenario("default").nominal_radius == pytest.approx(0.035)
    assert load_scenario("small_fruit").nominal_radius == pytest.approx(0.025)
    assert load_scenario("large_fruit").nominal_radius == pytest.approx(0.045)
