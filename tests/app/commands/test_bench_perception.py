"""``pickpoint bench perception``'s measurement, on synthetic frames (the rig part is the
harvest loop's observation planning, tested with the harvest)."""

from app.commands.bench.perception import perception_cycle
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
