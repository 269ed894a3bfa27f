"""``pickpoint results calibration-error``'s figure: the localisation error against the
calibration error, from the default cell's tuned-on calibrated data set (the table's own
collection; the runs are :func:`steps.calibration_error`)."""

from __future__ import annotations

import json
from pathlib import Path

from app.commands.calibration_error import markdown, plot
from app.commands.results.steps import Plan, calibration_error_result, scenario_data
from localisation.files import write_atomic

NAME = "calibration_error"


def figure(plan: Plan) -> Path | None:
    """``docs/results/calibration_error.png`` and ``.md`` from the sweep's JSON."""
    data, out = scenario_data(plan, "default"), calibration_error_result(plan)
    if not out.is_file():
        return None
    result = json.loads(out.read_text())
    plan.docs.mkdir(parents=True, exist_ok=True)
    png = plan.docs / f"{NAME}.png"
    plot(result, png)
    head = (
        "# Localisation error against calibration error\n\n"
        f"`pickpoint calibration-error --data {data} --json {out}`: {result['n_samples']} "
        f"samples, {result['draws']} draws of each error, {result['splits']} splits a draw. "
        "MED in mm: the mean of the draws, the worst draw in brackets.\n\n"
    )
    write_atomic(plan.docs / f"{NAME}.md", head + markdown(result) + f"\n![plot]({png.name})\n")
    return png
