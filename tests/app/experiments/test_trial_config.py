"""The harvest config follows the variety, in the trial and in the service's jobs alike: a grasp
as wide as the variety's largest fruit is the fruit, not a leaf between the fingers (a 77 mm
grasp of a tilted ellipsoidal orange was refused as "blocked" four times in a 27-attempt
trial)."""

from __future__ import annotations

import types

import pytest
from pydantic import ValidationError

from app.experiments.trial import _config
from app.harvest.config import HarvestConfig
from app.service.open_cell import CellSite
from app.service.settings import Settings
from robot.sim.client import RigChannel
from robot.sim.scenario import load_scenario


def widest_mm(name: str) -> float:
    c = _config(None, load_scenario(name), None)
    return 2e3 * c.radius * c.max_width_ratio


def test_round_fruit_of_one_size_keep_the_tight_width_check():
    assert widest_mm("default") == pytest.approx(2e3 * 0.035 * HarvestConfig.max_width_ratio)
    assert widest_mm("default") < 77


def test_a_variety_of_other_shapes_and_sizes_allows_its_largest_fruit():
    assert widest_mm("ellipsoid") > 2e3 * 0.035 * 1.2  # a semi-axis 20 % over the nominal
    assert 2e3 * 0.031 < widest_mm("small_fruit") < 2e3 * 0.035  # two sd up, not a 70 mm one


def test_a_given_config_is_kept_and_the_view_overridden():
    mine = HarvestConfig(radius=0.03)
    c = _config(mine, load_scenario("ellipsoid"), "above")
    assert c.max_width_ratio == mine.max_width_ratio and c.radius == 0.03 and c.observe == "above"


def _sim_site(scenario: str, **settings) -> CellSite:
    rig = types.SimpleNamespace(  # CellSite.of reads these; nothing is connected to
        scenario=load_scenario(scenario), channel=RigChannel("127.0.0.1", 1), process=None
    )
    return CellSite.of(Settings(_env_file=None, **settings), rig)


@pytest.mark.parametrize("name", ["default", "ellipsoid", "small_fruit"])
def test_the_services_jobs_check_the_width_as_the_trial_does(name):
    assert _sim_site(name).harvest_config == _config(None, load_scenario(name), None)


def test_a_real_cell_sets_its_varietys_largest_fruit():
    real = {"bin_position": [0.4, -0.5], "fruit_radius": 0.03}
    assert CellSite.of(Settings(_env_file=None, **real)).harvest_config.max_width_ratio == (
        HarvestConfig.max_width_ratio
    )
    c = CellSite.of(Settings(_env_file=None, fruit_radius_max=0.04, **real)).harvest_config
    assert c.radius == 0.03 and c.max_width_ratio == pytest.approx(0.042 / 0.03)
    assert _sim_site("default", fruit_radius_max=0.045).harvest_config.max_width_ratio == (
        pytest.approx(0.047 / 0.035)
    )


def test_a_largest_fruit_smaller_than_the_nominal_one_names_both_fields():
    with pytest.raises(ValidationError, match=r"FRUIT_RADIUS_MAX .* smaller than .*FRUIT_RADIUS"):
        Settings(_env_file=None, fruit_radius=0.035, fruit_radius_max=0.03)
