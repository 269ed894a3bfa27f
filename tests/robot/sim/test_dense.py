"""The shipped ``dense`` scenario: its counts and distances read from the world it loads, and
the real rig process started with it."""

from collections import Counter

import numpy as np
import pytest

from robot.sim import world as world_module
from robot.sim.reach import check_region_reachable
from robot.sim.scenario import ScenarioError, load_scenario
from robot.sim.world import generate_world, segment_distance, surface_gaps

DENSE_HOST, DENSE_PORT = "127.0.0.78", 1378  # beside the session's default rig


@pytest.fixture(scope="module", params=[0, 1, 2])
def world(request):
    return generate_world(load_scenario("dense", seed=request.param))


def test_dense_has_ten_fruit_and_fifteen_extra_branches(world):
    assert len(world.fruits) >= 10
    extra = [b for b in world.branches if b.fruit is None]
    assert len(extra) >= 15
    assert sorted(b.fruit for b in world.branches if b.fruit is not None) == [
        f.id for f in world.fruits
    ], "one branch to each fruit's stem"
    assert any(b.front for b in extra), "some extra branches grow among the fruit"


def test_dense_hangs_two_leaves_in_front_of_every_fruit(world):
    occluders = Counter(leaf.occludes for leaf in world.leaves if leaf.occludes is not None)
    assert {f.id: occluders[f.id] for f in world.fruits} == {f.id: 2 for f in world.fruits}
    for leaf in world.leaves:
        if leaf.occludes is not None:
            f = world.fruits[leaf.occludes]
            assert leaf.centre[0] < f.centre[0] - f.radius, "between the fruit and the robot"


def test_dense_fruit_are_as_close_as_15_mm_and_never_closer(world):
    gaps = [gap for *_, gap in surface_gaps(world.fruits)]  # spheres: skin to skin
    assert min(gaps) == pytest.approx(0.015, abs=1e-9)
    assert sum(abs(g - 0.015) < 1e-9 for g in gaps) >= 2, "at least two pairs at 15 mm"


def test_dense_branches_keep_clear_of_the_fruit_they_do_not_carry(world):
    for b in world.branches:
        for f in world.fruits:
            if b.fruit != f.id:
                assert segment_distance(f.centre, b.start, b.end) > f.radius + b.radius


def test_dense_fruit_are_as_reachable_as_the_defaults(world):
    default = load_scenario("default").fruit
    lo, hi = np.array(default.region_min), np.array(default.region_max)
    for f in world.fruits:
        assert np.all(f.centre >= lo - 1e-12) and np.all(f.centre <= hi + 1e-12)
        check_region_reachable(tuple(f.centre), tuple(f.centre))  # raises naming the corner


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "[tree]\nextra_branches = 3\nfront_branches = 4\n",
            r"tree: front_branches 4 is more than extra_branches 3",
        ),
        ("[fruit]\ncount = 6\nneighbours = 4\n", r"fruit: neighbours 4 is more than half"),
        (
            "[fruit]\nneighbours = 2\nneighbour_gap = 0.01\n",
            r"fruit: neighbour_gap 0\.01 m is below min_gap 0\.03 m",
        ),
        ("[tree]\noccluder_tries = 0\n", r"tree\.occluder_tries: Input should be greater"),
        ("[tree]\nbranch_clearance = -0.01\n", r"tree\.branch_clearance: Input should be"),
    ],
)
def test_the_new_fields_are_refused_naming_them(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_front_branches_without_room_are_a_clear_error(monkeypatch):
    monkeypatch.setattr(world_module, "FRONT_BRANCH_CLEARANCE", 1.0)  # no room anywhere
    with pytest.raises(ValueError, match=r"tree\.front_branches: placed 0 of 8 branches"):
        generate_world(load_scenario("dense"))


def test_the_rig_starts_on_dense_and_both_cameras_see_fruit(tmp_path):
    from robot.sim.process import sim_rig

    log_file = tmp_path / "rig.log"
    with sim_rig("dense", host=DENSE_HOST, port=DENSE_PORT, log_file=log_file) as rig:
        assert rig.channel.hello()["fruit_count"] == len(generate_world(rig.scenario).fruits)
        for camera in ("fixed", "eih"):
            header, _, _, instances = rig.channel.frame(camera, labels=True, timeout=10)
            seen = {label["id"] for label in header["labels"] if label["visible_pixels"] > 200}
            assert seen, f"the {camera} camera sees no fruit"
            assert len(np.unique(instances[instances >= 0])) >= len(seen)
        log = rig.channel.request("contact_log")[0]
        assert log["steps"] > 0 and log["contacts"] == [], "the arm at rest touches nothing"
