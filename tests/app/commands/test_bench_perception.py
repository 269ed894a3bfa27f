"""``pickpoint bench perception``'s measurement, on synthetic frames (the rig part is the
harvest loop's observation planning, tested with the harvest)."""

import pytest

from app.commands.bench.perception import perception_cycle, plot
from app.commands.bench.perception_side import MODES, compare
from app.commands.bench.served import worktree
from tests.fixtures.frames import frame


def test_the_cycle_is_timed_in_turn_and_side_by_side_with_every_stage():
    frames = {"views": [{cam: frame(cam) for cam in ("fix", "eih")}]}
    out = perception_cycle(frames, 3)
    views = out["views"]
    assert views["fruits_seen_by_both_median"] == 2
    for mode in ("in_turn", "side_by_side"):
        stages = views[mode]["stage_median_ms"]
        assert set(stages) == {"detect", "surface", "associate", "localise"}
        assert all(v > 0 for v in stages.values())
        assert 0.99 < sum(views[mode]["stage_share"].values()) < 1.01
        assert views[mode]["median_ms"] > stages["localise"]
    assert "sphere_fit" in out["methods"]


@pytest.mark.slow  # CI runs it in `make test-slow`: the default suite must stay well under 15 min
def test_the_baseline_runs_in_its_own_tree_interleaved_with_this_code(tmp_path):
    frames = {
        "views": [{cam: frame(cam) for cam in ("fix", "eih")}, {"fix": frame("fix"), "eih": None}]
    }
    with worktree("HEAD") as (tree, commit):
        out = compare(frames, 4, tree)
    views = out["views"]
    assert set(views) == {"frame_sets", "new", "old"} and views["frame_sets"] == 2
    for side in ("new", "old"):
        # the two sets alternate: both cameras see both fruit, then only the fixed camera
        assert views[side]["fruits_seen_by_both_median"] == 1
        for mode in MODES:
            assert views[side][mode]["median_ms"] > views[side][mode]["stage_median_ms"]["localise"]
    result = {"baseline": {"rev": "HEAD", "commit": commit}, "machine": "test", **out}
    plot(result, tmp_path / "perception.png")
    assert (tmp_path / "perception.png").stat().st_size > 10_000


@pytest.mark.slow  # CI runs it in `make test-slow`: the default suite must stay well under 15 min
def test_a_child_that_cannot_start_is_an_error_that_says_where(tmp_path):
    frames = {"views": [{cam: frame(cam) for cam in ("fix", "eih")}]}
    with pytest.raises(RuntimeError, match="perception child"):
        compare(frames, 1, tmp_path)  # not a checkout: its child would import this one's


def test_without_a_baseline_only_this_code_is_measured():
    frames = {"home": [{cam: frame(cam) for cam in ("fix", "eih")}]}
    out = compare(frames, 2, None)
    assert set(out["home"]) == {"frame_sets", "new"}
    assert out["home"]["new"]["fruits_seen_by_both_median"] == 2
