"""The trial's harvest config follows the scenario's variety: a grasp as wide as the variety's
largest fruit is the fruit, not a leaf between the fingers (a 77 mm grasp of a tilted
ellipsoidal orange was refused as "blocked" four times in a 27-attempt trial)."""

from __future__ import annotations

import pytest

from app.experiments.trial import _config
from app.harvest.config import HarvestConfig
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
