"""``pickpoint results scenarios``'s figure: every shipped scenario, calibrated, the best
methods side by side (MED over 20 splits), the best learned one, and how often ``shape_fit``'s
95 % region held the true centre. The runs behind it are :func:`steps.scenarios`."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from app.commands.results.steps import SCENARIOS, Plan, scenario_result
from localisation.files import write_atomic
from localisation.learners import LEARNERS

log = logging.getLogger(__name__)

SHOWN = ("shape_fit", "sphere_fit", "sphere_fit_free", "eye_in_hand_ray", "analytical_ray")
TARGET_MM = {"default": 1.0}  # the targets: 1 mm on the default cell, 2 mm elsewhere
OTHER_TARGET_MM = 2.0


def best_learned(result: dict) -> str | None:
    """The learned method with the lowest MED in ``result``."""
    learned = [m for m in result["methods"] if m in LEARNERS]
    return min(learned, key=lambda m: result["methods"][m]["med_mm"]) if learned else None


def rows(plan: Plan) -> dict[str, dict]:
    """Per scenario with results: the MED of each shown method, the best learned one, the
    best method overall and ``shape_fit``'s coverage."""
    out = {}
    for name in SCENARIOS:
        path = scenario_result(plan, name).with_suffix(".json")
        if not path.is_file():
            continue
        r = json.loads(path.read_text())
        ms = r["methods"]
        learned = best_learned(r)
        best = min(ms, key=lambda m: ms[m]["med_mm"])
        out[name] = {
            "n": r["n_samples"],
            "splits": r["splits"],
            "med": {m: ms[m]["med_mm"] for m in SHOWN if m in ms},
            "sd": {m: ms[m]["med_mm_sd"] for m in SHOWN if m in ms},
            "learned": learned,
            "learned_med": ms[learned]["med_mm"] if learned else None,
            "learned_sd": ms[learned]["med_mm_sd"] if learned else 0.0,
            "best": best,
            "best_med": ms[best]["med_mm"],
            "coverage": ms.get("shape_fit", {}).get("coverage_95"),
            "failures": ms.get("shape_fit", {}).get("failures"),
        }
    return out


def figure(plan: Plan) -> Path | None:
    """``docs/results/scenarios.png`` and ``.md``; None (and a warning) with no results."""
    table = rows(plan)
    if not table:
        log.warning("scenarios: no results yet")
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator

    names = list(table)
    series = [*SHOWN, "best learned"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.6), gridspec_kw={"width_ratios": [4, 1.3]})
    x, w = np.arange(len(names)), 0.8 / len(series)
    for i, m in enumerate(series):
        if m == "best learned":
            med = [table[n]["learned_med"] or np.nan for n in names]
            sd = [table[n]["learned_sd"] for n in names]
        else:
            med = [table[n]["med"].get(m, np.nan) for n in names]
            sd = [table[n]["sd"].get(m, 0.0) for n in names]
        a1.bar(x - 0.4 + (i + 0.5) * w, med, w, yerr=sd, capsize=2, label=m)
    for j, n in enumerate(names):
        t = TARGET_MM.get(n, OTHER_TARGET_MM)
        a1.plot([j - 0.45, j + 0.45], [t, t], "k--", lw=0.9)
    a1.set_xticks(x, [f"{n}\n(n={table[n]['n']})" for n in names])
    a1.set_yscale("log")
    a1.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    a1.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    a1.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    a1.set_ylabel("MED to the true centre (mm, log); -- target")
    a1.set_title("calibrated, 20 seeded 80/20 splits; learned: the scenario's best", fontsize=9)
    a1.legend(fontsize=7, ncol=3)
    a1.grid(axis="y", alpha=0.3)
    cov = [100 * (table[n]["coverage"] or np.nan) for n in names]
    a2.bar(x, cov, 0.6, color="#009e73")
    a2.axhspan(90, 98, color="0.85", zorder=0, label="target 90–98 %")
    a2.axhline(95, color="k", lw=0.8)
    a2.set_xticks(x, names, rotation=40, ha="right")
    a2.set_ylim(0, 100)
    a2.set_ylabel("true centres inside the 95 % region (%)")
    a2.set_title("shape_fit's uncertainty", fontsize=9)
    a2.legend(fontsize=7, loc="lower right")
    fig.suptitle("The shipped scenarios, calibrated: MED per method", fontsize=10)
    fig.tight_layout()
    plan.docs.mkdir(parents=True, exist_ok=True)
    png = plan.docs / "scenarios.png"
    fig.savefig(png, dpi=90)
    plt.close(fig)
    write_atomic(plan.docs / "scenarios.md", markdown(table))
    return png


def markdown(table: dict[str, dict]) -> str:
    head = " | ".join(f"`{m}`" for m in SHOWN)
    lines = [
        f"| scenario | n | {head} | best learned | best | target | shape_fit 95 % coverage |",
        "|---|---:|" + "---:|" * len(SHOWN) + "---|---|---:|---:|",
    ]
    for n, r in table.items():
        meds = " | ".join(_mm(r["med"].get(m)) for m in SHOWN)
        learned = f"`{r['learned']}` {_mm(r['learned_med'])}" if r["learned"] else "–"
        t = TARGET_MM.get(n, OTHER_TARGET_MM)
        met = "met" if r["best_med"] <= t else "missed"
        cov = "–" if r["coverage"] is None else f"{100 * r['coverage']:.1f} %"
        lines.append(
            f"| {n} | {r['n']} | {meds} | {learned} | `{r['best']}` {_mm(r['best_med'])} "
            f"| ≤ {t:.1f} ({met}) | {cov} |"
        )
    return "\n".join(lines) + "\n"


def _mm(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}"
