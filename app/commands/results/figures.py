"""The README's figures, drawn from the raw outputs of :mod:`app.commands.results.steps`: one
PNG and one small Markdown table per figure in ``docs/results/``. A figure whose outputs are
missing is skipped with a warning; one with some of them is drawn from those it has."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

import numpy as np

from app.commands.bench.detector import plot as plot_detector
from app.commands.results import calibration_error
from app.commands.results.scenarios import figure as scenarios
from app.commands.results.steps import CALIBRATIONS, Plan
from app.experiments.trial import PAPER_SUCCESS
from localisation.evaluation import METHODS, PAPER_MED_MM
from localisation.files import write_atomic

log = logging.getLogger(__name__)

TRIAL_METHODS = ("eye_in_hand", "analytical", "adaboost", "sphere_fit")
# issue 6's targets against the simulator's truth: (degrees, mm)
CALIBRATION_TARGET = {"eye_in_hand": (0.1, 1.0), "fixed": (0.2, 2.0)}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plain_log(ax: Axes, axis: str = "y") -> None:
    """A log axis with plain numbers (0.1, 0.2, 1, 10) instead of powers of ten."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    which = ax.yaxis if axis == "y" else ax.xaxis
    which.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    which.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    which.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _role(seed: int, seeds: tuple[int, ...]) -> str:
    return f"seed {seed} ({'tuned on' if seed == seeds[0] else 'unseen'})"


def _save(fig: Figure, plan: Plan, name: str, table: str) -> Path:
    plan.docs.mkdir(parents=True, exist_ok=True)
    png = plan.docs / f"{name}.png"
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    _plt().close(fig)
    write_atomic(plan.docs / f"{name}.md", table)
    return png


def _f(x: float | None, fmt: str = ".2f") -> str:
    return "–" if x is None else format(x, fmt)


def table1(plan: Plan) -> Path | None:
    """Table I against the paper: MED per method, nominal and calibrated, on every seed."""
    runs = {}
    for s in plan.seeds:
        for cal in CALIBRATIONS:
            if r := _load(plan.results / f"table-s{s}-{cal}.json"):
                how = " (re-expressed)" if "re-expressed" in str(r.get("data")) else ""
                runs[f"{_role(s, plan.seeds)}, {cal}{how}"] = r
    return _med_figure(plan, "table1", runs, "Table I on the default cell, MED (mm)")


def _med_figure(plan: Plan, name: str, runs: dict[str, dict], title: str) -> Path | None:
    if not runs:
        log.warning("%s: no results yet", name)
        return None
    methods = [m for m in METHODS if any(m in r["methods"] for r in runs.values())]
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 4.6))
    x, w = np.arange(len(methods)), 0.8 / len(runs)
    ceiling = 30.0  # mm: above it a bar is cut and its value written on it
    for i, (label, r) in enumerate(runs.items()):
        med = np.array([r["methods"].get(m, {}).get("med_mm", np.nan) for m in methods])
        sd = [r["methods"].get(m, {}).get("med_mm_sd", 0.0) for m in methods]
        n = r["n_samples"]
        at = x - 0.4 + (i + 0.5) * w
        ax.bar(at, med, w, yerr=sd, capsize=2, label=f"{label} (n={n})")
        for xi, v in zip(at, med, strict=True):
            if v > ceiling:
                ax.text(xi, ceiling * 0.98, f"{v:.0f}", rotation=90, ha="center", va="top")
    paper = [PAPER_MED_MM.get(m, np.nan) for m in methods]
    ax.scatter(x, paper, color="k", marker="_", s=400, zorder=3, label="paper (Table I)")
    ax.set_xticks(x, methods, rotation=40, ha="right")
    ax.set_ylabel("mean Euclidean distance to G (mm)")
    ax.set_ylim(0, ceiling)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    ax.grid(axis="y", alpha=0.3)
    head = " | ".join(runs)
    lines = [
        f"| method | paper | {head} |",
        "|---|---:|" + "---:|" * len(runs),
    ]
    for m in methods:
        cells = " | ".join(
            _f(r["methods"][m]["med_mm"]) if m in r["methods"] else "–" for r in runs.values()
        )
        lines.append(f"| `{m}` | {_f(PAPER_MED_MM.get(m))} | {cells} |")
    return _save(fig, plan, name, "\n".join(lines) + "\n")


def trial(plan: Plan) -> Path | None:
    """The harvest trial against the paper's success rates, on every seed."""
    runs = {
        _role(s, plan.seeds): r
        for s in plan.seeds
        if (r := _load(plan.results / f"trial-s{s}-x{plan.attempts}.json"))
    }
    if not runs:
        log.warning("trial: no results yet")
        return None
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.2))
    x, w = np.arange(len(TRIAL_METHODS)), 0.8 / (len(runs) + 1)
    for i, (label, r) in enumerate(runs.items()):
        ms = r["methods"]
        rate = [ms[m]["success_rate"] * 100 if m in ms else np.nan for m in TRIAL_METHODS]
        n = max(ms[m]["attempts"] for m in ms)
        part = "" if r.get("complete") else ", incomplete"
        bars = a1.bar(x - 0.4 + (i + 0.5) * w, rate, w, label=f"{label}: {n} attempts/method{part}")
        counts = [
            f"{ms[m]['successes']}/{ms[m]['attempts']}" if m in ms else "" for m in TRIAL_METHODS
        ]
        a1.bar_label(bars, labels=counts, fontsize=7)
        errs = [
            [e for rec in ms.get(m, {}).get("records", []) for e in rec["localisation_error_mm"]]
            or [np.nan]
            for m in TRIAL_METHODS
        ]
        box = 0.8 / len(runs)
        a2.boxplot(
            errs,
            positions=x - 0.4 + (i + 0.5) * box,
            widths=box * 0.8,
            showfliers=False,
            patch_artist=True,
            boxprops={"facecolor": f"C{i}", "alpha": 0.6},
            medianprops={"color": "k"},
        )
    paper = [PAPER_SUCCESS.get(m, np.nan) * 100 for m in TRIAL_METHODS]
    a1.bar(x - 0.4 + (len(runs) + 0.5) * w, paper, w, color="0.6", label="paper")
    a1.set_xticks(x, TRIAL_METHODS)
    a1.set_ylim(0, 105)
    a1.set_ylabel("success: detached and in the bin (%)")
    a1.legend(fontsize=7, loc="lower right")
    a1.grid(axis="y", alpha=0.3)
    a2.set_xticks(x, TRIAL_METHODS)
    a2.set_yscale("log")
    _plain_log(a2)
    a2.set_ylabel("localisation error per try (mm, log)")
    a2.set_title("the seeds in the colours of the left panel", fontsize=8)
    a2.grid(axis="y", alpha=0.3)
    some = next(iter(runs.values()))
    fig.suptitle(
        f"Harvest trial, {some['positions']} positions × {some['attempts_per_position']} "
        f"attempts, calibrated, on {some.get('machine', '?')}",
        fontsize=10,
    )
    lines = [
        "| seed | method | success | paper | cycle, robot s (median) | loc. error mm (median) "
        "| outcomes |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for label, r in runs.items():
        for m in TRIAL_METHODS:
            q = r["methods"].get(m)
            if q is None:
                continue
            outcomes = ", ".join(f"{k} {v}" for k, v in sorted(q["outcomes"].items()))
            lines.append(
                f"| {label} | `{m}` | {q['successes']}/{q['attempts']} "
                f"({q['success_rate']:.1%}) | {_f(PAPER_SUCCESS.get(m), '.1%')} "
                f"| {_f(q['cycle_time_s_median'])} "
                f"| {_f(q['localisation_error_mm_median'], '.1f')} | {outcomes} |"
            )
    return _save(fig, plan, "trial", "\n".join(lines) + "\n")


def detector(plan: Plan) -> Path | None:
    """AP50, recall, box-centre error and time per frame on each held-out seed."""
    runs = [
        (f"seed {s} ({'held-out set' if i == 0 else 'unseen'})", r)
        for i, s in enumerate(plan.detector_seeds)
        if (r := _load(plan.results / f"detector-s{s}.json"))
    ]
    if not runs:
        log.warning("detector: no results yet")
        return None
    png = plan.docs / "detector.png"
    plan.docs.mkdir(parents=True, exist_ok=True)
    plot_detector(runs, png)
    lines = [
        "| images | detector | AP50 | recall (≥ half visible) | centre error median / p95 (px) "
        "| ms per frame |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for label, r in runs:
        for key, name in (("shipped_model", "shipped"), ("colour_baseline", "colour")):
            q = r[key]
            ce = q["centre_error_px"]
            lines.append(
                f"| {label}, {q['images']} | {name} | {q['ap50']:.3f} | {q['recall_visible']:.3f} "
                f"| {ce['median']:.2f} / {ce['p95']:.2f} | {q['median_inference_ms']:.1f} |"
            )
    write_atomic(plan.docs / "detector.md", "\n".join(lines) + "\n")
    return png


def calibration(plan: Plan) -> Path | None:
    """Each hand-eye method's error against the rig's truth, the fixed camera's, and the
    nominal mounting's (the scenario's stated calibration error)."""
    from robot.sim.scenario import load_scenario

    eih = _load(plan.calibration / "eih.json")
    fixed = _load(plan.calibration / "fixed.json")
    if eih is None and fixed is None:
        log.warning("calibration: no calibration files in %s", plan.calibration)
        return None
    err = load_scenario("default").calibration_error
    bars: list[tuple[str, float, float, str]] = [
        ("eih nominal", err.eih_rotation_deg, err.eih_translation_mm, "0.7")
    ]
    if eih:
        for m, q in eih["details"]["methods"].items():
            e = q["truth_error"]
            kept = " (kept)" if m == eih["method"] else ""
            bars.append((f"eih {m}{kept}", e["rotation_deg"], e["translation_mm"], "C0"))
    bars.append(("fixed nominal", err.fixed_rotation_deg, err.fixed_translation_mm, "0.7"))
    if fixed:
        e = fixed["details"]["truth_error"]
        bars.append(("fixed PnP", e["rotation_deg"], e["translation_mm"], "C1"))
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = [b[0] for b in bars]
    for ax, k, unit in ((axes[0], 1, "°"), (axes[1], 2, "mm")):
        drawn = ax.bar(names, [b[k] for b in bars], color=[b[3] for b in bars])
        ax.bar_label(drawn, fmt="%.2f", fontsize=7)
        for kind, c in (("eye_in_hand", "C0"), ("fixed", "C1")):
            ax.axhline(CALIBRATION_TARGET[kind][k - 1], color=c, ls="--", lw=0.8)
        ax.set_yscale("log")
        _plain_log(ax)
        ax.set_ylabel(f"error against the truth ({unit}, log)")
        ax.tick_params(axis="x", rotation=40)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("rotation (dashed: the targets, eih blue, fixed orange)", fontsize=9)
    axes[1].set_title("translation", fontsize=9)
    lines = ["| calibration | rotation (°) | translation (mm) |", "|---|---:|---:|"]
    lines += [f"| {n} | {r:.3f} | {t:.2f} |" for n, r, t, _ in bars]
    return _save(fig, plan, "calibration", "\n".join(lines) + "\n")


def performance(plan: Plan) -> Path | None:
    """The perception cycle's stages, the learners' one-sample prediction, IK."""
    perception = _load(plan.results / "bench-perception.json")
    learners = _load(plan.results / "bench-learners.json")
    ik = _load(plan.results / "bench-ik.json")
    if not (perception or learners):
        log.warning("performance: no results yet")
        return None
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.2))
    lines = []
    if perception:
        rows = [
            (f"{where}, {mode.replace('_', ' ')}", perception[where][mode])
            for where in ("home", "views")
            for mode in ("in_turn", "side_by_side")
        ]
        left = np.zeros(len(rows))
        for stage in ("detect", "surface", "associate", "localise"):
            v = np.array([r["stage_median_ms"][stage] for _, r in rows])
            a1.barh([n for n, _ in rows], v, left=left, label=stage)
            left += v
        for i, (_, r) in enumerate(rows):
            a1.plot(r["median_ms"], i, "k|", ms=14)
        a1.set_xlabel("ms: stage medians stacked; | the cycle's median")
        a1.set_title("pickpoint bench perception", fontsize=9)
        a1.legend(fontsize=7)
        lines += ["| perception cycle | median ms | p90 ms |", "|---|---:|---:|"]
        lines += [f"| {n} | {r['median_ms']:.2f} | {r['p90_ms']:.2f} |" for n, r in rows]
    if learners:
        names = list(learners["methods"])
        x = np.arange(len(names))
        for off, key, label in (
            (-0.2, "onnx_us", "onnxruntime"),
            (0.2, "sklearn_us", "scikit-learn"),
        ):
            a2.bar(x + off, [learners["methods"][n][key] for n in names], 0.4, label=label)
        a2.axhline(learners["target_onnx_us"], color="k", ls="--", lw=0.8, label="target 50 µs")
        a2.set_xticks(x, names, rotation=40)
        a2.set_yscale("log")
        _plain_log(a2)
        a2.set_ylabel("one-sample prediction (µs, log)")
        a2.set_title("pickpoint bench learners", fontsize=9)
        a2.legend(fontsize=7)
        lines += ["", "| learner | onnxruntime µs | scikit-learn µs |", "|---|---:|---:|"]
        lines += [
            f"| `{n}` | {q['onnx_us']:.1f} | {q['sklearn_us']:.1f} |"
            for n, q in learners["methods"].items()
        ]
    if ik:
        lines += [
            "",
            f"IK: {ik['success_rate']:.1%} of {ik['poses']} poses, median {ik['median_ms']:.2f} ms "
            f"(p90 {ik['p90_ms']:.2f}); FK {ik['median_fk_us']:.1f} µs",
        ]
    machine = (perception or learners)["machine"]
    fig.suptitle(f"Performance on {machine}", fontsize=10)
    return _save(fig, plan, "performance", "\n".join(lines) + "\n")


FIGURES: dict[str, Callable[[Plan], Path | None]] = {
    "calibration": calibration,
    "table": table1,
    "trial": trial,
    "detector": detector,
    "scenarios": scenarios,
    "calibration-error": calibration_error.figure,
    "performance": performance,
}
