"""``pickpoint results scenarios``'s figure: every shipped scenario, calibrated, the best
methods side by side (MED over 20 splits), the best learned one, and how often ``shape_fit``'s
95 % region held the true centre. The runs behind it are :func:`steps.scenarios`."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.commands.results.steps import SCENARIOS, Plan, scenario_result
from localisation.files import write_atomic
from localisation.learners import LEARNERS

if TYPE_CHECKING:
    from matplotlib.axes import Axes

log = logging.getLogger(__name__)

SHOWN = ("shape_fit", "sphere_fit", "sphere_fit_free", "eye_in_hand_ray", "analytical_ray")
TARGET_MM = {"default": 1.0}  # the targets: 1 mm on the default cell, 2 mm elsewhere
OTHER_TARGET_MM = 2.0


def best_learned(result: dict) -> str | None:
    """The learned method with the lowest MED in ``result``."""
    learned = [m for m in result["methods"] if m in LEARNERS]
    return min(learned, key=lambda m: result["methods"][m]["med_mm"]) if learned else None


def seed_label(plan: Plan, seed: int) -> str:
    """How the figures name a seed: the first of ``plan.seeds`` is the one tuned on."""
    if seed == plan.seeds[0]:
        return f"seed {seed} (tuned on)"
    return f"seed {seed} (unseen, never looked at)"


def rows(plan: Plan, seed: int | None = None) -> dict[str, dict]:
    """Per scenario with results at ``seed`` (default: the tuned-on one): the MED of each
    shown method, the best learned one, the best method overall and ``shape_fit``'s
    coverage."""
    out = {}
    for name in SCENARIOS:
        path = scenario_result(plan, name, seed).with_suffix(".json")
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


def tables(plan: Plan) -> dict[int, dict[str, dict]]:
    """:func:`rows` for each seed of ``plan.seeds`` that has any, the tuned-on seed first."""
    return {seed: t for seed in plan.seeds if (t := rows(plan, seed))}


def figure(plan: Plan) -> Path | None:
    """``docs/results/scenarios.png`` and ``.md``: one MED panel per seed with results (the
    tuned-on seed's, then the unseen ones', on one axis) and the coverage of both; None (and a
    warning) with no results."""
    by_seed = tables(plan)
    if not by_seed:
        log.warning("scenarios: no results yet")
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator

    names = [n for n in SCENARIOS if any(n in t for t in by_seed.values())]
    x = np.arange(len(names))
    k = len(by_seed)
    fig, axes = plt.subplots(
        1,
        k + 1,
        figsize=(7.5 * k + 2.5, 4.8),
        gridspec_kw={"width_ratios": [4] * k + [1.4]},
    )
    meds = axes[:k]
    for ax, (seed, table) in zip(meds, by_seed.items(), strict=True):
        _med_panel(ax, names, table)
        ax.set_title(seed_label(plan, seed), fontsize=10)
    # one log axis for every seed, from the bars (a wide error bar does not stretch it)
    shown = [v for t in by_seed.values() for r in t.values() for v in _bars(r) if v > 0]
    lo, hi = 0.6 * min(shown), 1.6 * max(shown)
    for ax in meds:
        ax.set_ylim(lo, hi)
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
        ax.grid(axis="y", alpha=0.3)
    meds[0].set_ylabel("MED to the true centre (mm, log); -- target")
    meds[0].legend(fontsize=7, ncol=3)
    cov_ax = axes[k]
    w = 0.8 / k
    for i, (seed, table) in enumerate(by_seed.items()):
        cov = [100 * (table[n]["coverage"] or np.nan) if n in table else np.nan for n in names]
        hatch = None if seed == plan.seeds[0] else "//"
        cov_ax.bar(
            x - 0.4 + (i + 0.5) * w,
            cov,
            w,
            color="#009e73",
            alpha=1.0 if hatch is None else 0.55,
            hatch=hatch,
            edgecolor="k",
            lw=0.4,
        )
    cov_ax.axhspan(90, 98, color="0.85", zorder=0)
    cov_ax.axhline(95, color="k", lw=0.8)
    cov_ax.set_xticks(x, names, rotation=40, ha="right")
    covs = [100 * r["coverage"] for t in by_seed.values() for r in t.values() if r["coverage"]]
    cov_ax.set_ylim(min([50.0, *covs]) - 5, 101)
    cov_ax.set_ylabel("true centres inside the 95 % region (%)")
    unseen = "; hatched: unseen seed" if k > 1 else ""
    cov_ax.set_title(f"shape_fit's uncertainty\n(grey: target 90–98 %{unseen})", fontsize=9)
    fig.suptitle(
        "The shipped scenarios, calibrated: MED per method over 20 seeded 80/20 splits "
        "(learned: the scenario's best)",
        fontsize=10,
    )
    fig.tight_layout()
    plan.docs.mkdir(parents=True, exist_ok=True)
    png = plan.docs / "scenarios.png"
    fig.savefig(png, dpi=80, bbox_inches="tight")
    plt.close(fig)
    write_atomic(plan.docs / "scenarios.md", document(plan, by_seed))
    return png


def _med_panel(ax: Axes, names: list[str], table: dict[str, dict]) -> None:
    series = [*SHOWN, "best learned"]
    x, w = np.arange(len(names)), 0.8 / len(series)
    for i, m in enumerate(series):
        if m == "best learned":
            med = [(table[n]["learned_med"] or np.nan) if n in table else np.nan for n in names]
            sd = [table[n]["learned_sd"] if n in table else 0.0 for n in names]
        else:
            med = [table[n]["med"].get(m, np.nan) if n in table else np.nan for n in names]
            sd = [table[n]["sd"].get(m, 0.0) if n in table else 0.0 for n in names]
        ax.bar(x - 0.4 + (i + 0.5) * w, med, w, yerr=sd, capsize=2, label=m)
    xt = ax.get_xaxis_transform()  # x in data, y in the axes' fraction
    for j, n in enumerate(names):
        t = TARGET_MM.get(n, OTHER_TARGET_MM)
        ax.plot([j - 0.45, j + 0.45], [t, t], "k--", lw=0.9)
        if n not in table:
            ax.text(j, 0.5, "not run", ha="center", fontsize=7, color="0.4", transform=xt)
    ax.set_xticks(x, [f"{n}\n(n={table[n]['n']})" if n in table else n for n in names])
    ax.set_yscale("log")


def _bars(r: dict) -> list[float]:
    return [*r["med"].values(), *([r["learned_med"]] if r["learned_med"] else [])]


def document(plan: Plan, by_seed: dict[int, dict[str, dict]]) -> str:
    """One table per seed, each under its seed's name (tuned on, or unseen)."""
    parts = []
    for seed, table in by_seed.items():
        parts.append(f"**{seed_label(plan, seed)}**\n\n{markdown(table)}")
    return "\n".join(parts)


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
