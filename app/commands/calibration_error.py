"""``pickpoint calibration-error``: how the localisation error grows with the calibration error
the cell starts with, from one calibrated data set (:mod:`app.experiments.calibration_error`),
as a JSON file, a plot and a Markdown table with the tolerance that keeps each method within
a target."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.commands.arg_types import comma_separated

TARGET_MM = 2.0  # the bar for the shipped scenarios


_floats = comma_separated(float, "numbers")


def register(sub: argparse._SubParsersAction) -> None:
    from app.experiments import calibration_error as ce

    p = sub.add_parser(
        "calibration-error",
        help="score a calibrated data set as cells whose calibrations are off would have seen it",
        description="Both cameras' poses are moved by known errors (rotation about the camera, "
        "shift of it; random directions, --draws of each) and the data set's points "
        "re-expressed through them; every method is then scored as by evaluate.",
    )
    p.add_argument("--data", type=Path, required=True, help="a calibrated data set (collect)")
    p.add_argument("--json", type=Path, required=True, metavar="OUT", help="results (JSON)")
    p.add_argument("--plot", type=Path, metavar="OUT.png", help="default: --json with .png")
    p.add_argument("--report", type=Path, metavar="OUT.md", help="also a Markdown table")
    p.add_argument("--methods", default=",".join(ce.METHODS), help="comma-separated")
    p.add_argument("--rotations-deg", type=_floats, default=ce.ROTATIONS_DEG)
    p.add_argument("--translations-mm", type=_floats, default=ce.TRANSLATIONS_MM)
    p.add_argument("--draws", type=int, default=4, help="random error directions per size")
    p.add_argument("--splits", type=int, default=5, help="80/20 splits per draw (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.experiments import calibration_error as ce
    from localisation.dataset import load_dataset
    from localisation.evaluation import METHODS
    from localisation.files import write_atomic

    methods = [m for m in args.methods.split(",") if m]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods or args.draws < 1:
        print(
            f"pickpoint calibration-error: unknown method(s) {unknown} or --draws under 1; "
            f"methods: {', '.join(METHODS)}"
        )
        return 2
    try:
        obs, g, meta = load_dataset(args.data)
        missing = {"T_base_fix_calibration", "T_flange_eih_calibration"} - meta.keys()
        if missing:
            raise ValueError(f"{args.data} has no {sorted(missing)}: collect it with --calibration")
        result = ce.sensitivity(
            obs,
            g,
            meta,
            methods=methods,
            sweep=ce.levels(args.rotations_deg, args.translations_mm),
            draws=args.draws,
            splits=args.splits,
            seed=args.seed,
            progress=lambda k, n: print(f"calibration-error: {k}/{n} evaluations", flush=True),
        )
    except (FileNotFoundError, ValueError) as e:
        print(f"pickpoint calibration-error: {e}")
        return 2
    result["data"] = str(args.data)
    write_atomic(args.json, json.dumps(result, indent=2))
    png = args.plot or args.json.with_suffix(".png")
    plot(result, png)
    table = markdown(result)
    if args.report:
        write_atomic(args.report, table + f"\n![error against calibration error]({png.name})\n")
    print(table)
    print(f"calibration-error: results in {args.json}, plot in {png}")
    return 0


def markdown(result: dict, target_mm: float = TARGET_MM) -> str:
    """Each method's MED (mean of the draws, worst draw in brackets) per error, and the
    largest rotation and shift that keep its worst draw within ``target_mm``."""
    from app.experiments.calibration_error import sweep_rows, tolerance

    methods = list(result["levels"][0]["med_mm"])
    head = ["calibration error"] + [f"`{m}`" for m in methods]
    lines = ["| " + " | ".join(head) + " |", "|---" + "|---:" * len(methods) + "|"]
    for row in result["levels"]:
        r, t = row["rotation_deg"], row["translation_mm"]
        what = "none (as calibrated)" if r == t == 0 else (f"{r:g}°" if r else f"{t:g} mm")
        cells = [f"{sum(v) / len(v):.2f} ({max(v):.2f})" for v in row["med_mm"].values()]
        lines.append(f"| {what} | " + " | ".join(cells) + " |")
    for sweep, unit in (("rotation", "°"), ("translation", " mm")):
        key, rows = sweep_rows(result, sweep)
        tried = [r[key] for r in rows if r[key] > 0]
        cells = []
        for m in methods:
            tol = tolerance(result, m, sweep, target_mm)
            if tol is None:
                cells.append("–")
            elif tol == 0 and tried:
                cells.append(f"< {tried[0]:g}{unit}")  # (the smallest error tried misses)
            else:
                cells.append(f"{tol:g}{unit}")
        lines.append(f"| ≤ {target_mm:g} mm up to ({sweep}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path, target_mm: float = TARGET_MM) -> None:
    """MED against the rotation error and against the shift, per method: the mean of the draws
    and the band from the best draw to the worst."""
    import matplotlib

    from app.experiments.calibration_error import sweep_rows

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110, sharey=True)
    methods = list(result["levels"][0]["med_mm"])
    for ax, (sweep, label) in zip(
        axes,
        (
            ("rotation", "rotation error of each camera (deg)"),
            ("translation", "position error of each camera (mm)"),
        ),
        strict=True,
    ):
        key, rows = sweep_rows(result, sweep)
        x = [r[key] for r in rows]
        for m in methods:
            v = [r["med_mm"][m] for r in rows]
            (line,) = ax.plot(x, [sum(d) / len(d) for d in v], marker="o", label=m)
            ax.fill_between(
                x, [min(d) for d in v], [max(d) for d in v], alpha=0.15, color=line.get_color()
            )
        ax.axhline(target_mm, color="k", ls="--", lw=0.8, label=f"{target_mm:g} mm target")
        ax.axhline(4.40, color="grey", ls=":", lw=0.8, label="paper's AdaBoost, 4.40 mm")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("MED to G (mm)")
    axes[0].set_yscale("log")
    axes[1].legend(fontsize=8)
    fig.suptitle(
        f"Localisation error against calibration error — {result.get('scenario')}, "
        f"{result['n_samples']} samples, {result['draws']} draws a size"
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
