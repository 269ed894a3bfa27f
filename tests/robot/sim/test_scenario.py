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
        ("[robot]\nhost = '0.0.0.0'\n", r"robot\.host: '0\.0\.0\.0' is not a loopback address"),
        ("[robot]\nhost = '192.168.1.20'\n", r"robot\.host: .* no access control"),
        ("[robot]\nhost = 'robot.example'\n", r"robot\.host: 'robot\.example' is not a loopback"),
        (
            "[robot]\ninitial_q = [0.0, -0.5, 0.0, -2.2, 0.0, 1.7, 3.2]\n",
            r"robot\.initial_q: joint 7 target 3\.2000 rad is above its upper limit 3\.0159",
        ),
        (
            "[robot]\ninitial_q = [0.0, -0.5, 0.0, -0.05, 0.0, 1.7, 0.785]\n",
            r"robot\.initial_q: joint 4 target -0\.0500 rad is above its upper limit",
        ),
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


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.93", "::1", "localhost"])
def test_loopback_robot_hosts_are_accepted(tmp_path, host):
    assert load_scenario(write(tmp_path, f"[robot]\nhost = '{host}'\n")).robot.host == host


def test_a_scenario_that_is_not_utf8_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes("description = 'naranja de València'\n".encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"latin1\.toml: not UTF-8 text .* byte 0xe8"):
        load_scenario(path)


def test_robot_overrides_are_validated_as_a_files_are():
    scenario = load_scenario("default")
    moved = scenario.with_robot(host="127.0.0.93", rig_port=1393)
    assert (moved.robot.host, moved.robot.rig_port) == ("127.0.0.93", 1393)
    assert moved.robot.initial_q == scenario.robot.initial_q
    with pytest.raises(ScenarioError, match=r"robot\.host: '10\.1\.2\.3' is not a loopback"):
        scenario.with_robot(host="10.1.2.3")
    with pytest.raises(ScenarioError, match=r"robot\.rig_port"):
        scenario.with_robot(rig_port=80)


def test_sim_refuses_a_non_loopback_host_before_starting(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "sim", "--host", "0.0.0.0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert "robot.host: '0.0.0.0' is not a loopback address" in out.stdout
    assert "rig ready" not in out.stdout + out.stderr
