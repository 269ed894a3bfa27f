"""The trial's contact accounting, Markdown and plot, from records as the trial writes them."""

from collections import Counter

from app.experiments.trial import summarise
from app.experiments.trial_report import attempt_contacts, contact_summary, plot, report_markdown


def _pair(toucher, body, touched, geom):
    return {
        "toucher": toucher,
        "toucher_body": body,
        "touched": touched,
        "touched_geom": geom,
        "first_s": 1.0,
        "last_s": 1.2,
        "steps": 200,
        "max_normal_force_n": 3.0,
    }


LOG = {
    "contacts": [
        _pair("hand", "robot0_left_finger", "fruit", "fruit3"),
        _pair("hand", "robot0_right_finger", "fruit", "fruit3"),
        _pair("link", "robot0_fr3_link6", "branch", "branch7"),
        _pair("held_fruit", "fruit3", "fruit", "fruit5"),
        _pair("held_fruit", "fruit3", "bin", "bin_bottom"),
        _pair("hand", "robot0_hand", "leaf", "leaf40"),
    ]
}


def _record(k, contacts, knocked=()):
    return {
        "fruit": 3,
        "attempt": k + 1,
        "method": "sphere_fit",
        "success": True,
        "outcome": "picked",
        "tries": ["picked"],
        "localisation_error_mm": [3.0],
        "cycle_time_s": 5.0,
        "wall_time_s": 9.0,
        "timings_s": {},
        "detail": "",
        "knocked_off": list(knocked),
        "contacts": contacts,
    }


def test_the_target_is_told_from_the_other_fruit():
    classes = [c["cls"] for c in attempt_contacts(LOG, target=3)]
    assert classes == [
        "hand→target",
        "hand→target",
        "link→branch",
        "held_fruit→other_fruit",
        "held_fruit→bin",
        "hand→leaf",
    ]
    assert attempt_contacts(LOG, target=5)[0]["cls"] == "hand→other_fruit"


def test_an_attempt_with_no_contact_counts_none():
    assert attempt_contacts({"contacts": []}, target=3) == []
    s = contact_summary([_record(0, [])])
    assert s == {"pairs": {}, "attempts": {}, "attempts_with_collision": 0}


def test_summary_counts_pairs_and_attempts_per_class():
    touched = attempt_contacts(LOG, target=3)
    s = contact_summary([_record(0, touched), _record(1, touched[:2]), _record(2, [])])
    assert s["pairs"]["hand→target"] == 4 and s["attempts"]["hand→target"] == 2
    assert s["pairs"]["link→branch"] == 1 and s["attempts"]["link→branch"] == 1
    assert s["attempts_with_collision"] == 1


def test_markdown_and_plot_show_contacts_and_knock_offs(tmp_path):
    touched = attempt_contacts(LOG, target=3)
    records = {"sphere_fit": [_record(0, touched, knocked=[5]), _record(1, [])]}
    result = {**summarise(records, 2, 1, Counter()), "complete": True}
    assert result["methods"]["sphere_fit"]["contacts"]["attempts_with_collision"] == 1
    md = report_markdown(result)
    assert "| link→branch ✱ | 1 (1) |" in md
    assert "| hand→trunk ✱ | 0 (0) |" in md, "a collision class at zero is still listed"
    assert "| held_fruit→bin · | 1 (1) |" in md
    assert "| attempts with a ✱ collision | 1 |" in md
    assert "sphere_fit: 1 other fruit knocked off" in md
    png = tmp_path / "trial.png"
    plot(result, png)
    assert png.stat().st_size > 10_000


def test_old_records_without_contacts_still_summarise():
    old = _record(0, [])
    del old["contacts"]
    result = summarise({"adaboost": [old]}, 1, 1, Counter())
    assert result["methods"]["adaboost"]["contacts"]["pairs"] == {}
    assert "## Contacts" in report_markdown(result)


def test_markdown_states_the_rigs_physics_rate():
    result = summarise({"sphere_fit": [_record(0, [])]}, 1, 1, Counter())
    result["rig_physics"] = [{"world": 0, "physics_hz": 999.4, "overruns": 0}]
    assert "world 0: 999 Hz, 0 overruns" in report_markdown(result)


def test_the_attempts_planning_views_and_error_by_axis_are_summarised_and_shown():
    recs = []
    for k, (ms, views, xyz) in enumerate(
        [(5.0, 1, [1, 2, 3]), (15.0, 2, [3, 4, 5]), (400.0, 3, [5, 0, 1])]
    ):
        recs.append(
            {**_record(k, []), "detour_planning_ms": ms, "views": views, "error_xyz_mm": xyz}
        )
    old = _record(3, [])  # a record from before these fields: counted out, not as zero
    result = {**summarise({"shape_fit": [*recs, old]}, 4, 1, Counter()), "observe": "above"}
    m = result["methods"]["shape_fit"]
    assert m["detour_planning_ms_median"] == 15.0 and m["detour_planning_ms_p95"] == 400.0
    assert m["views_mean"] == 2.0 and m["error_xyz_mm_median"] == [3.0, 2.0, 3.0]
    md = report_markdown(result)
    assert "First view: above" in md
    assert "| shape_fit | 15.0 / 400.0 | 2.00 | 3.0 / 2.0 / 3.0 |" in md
