"""What a harvest trial's attempts touched, and the trial's Markdown and plot.

An attempt's contacts come from the rig's contact log (``contact_log`` in
robot/sim/protocol.py): every robot–world pair that touched during the attempt, accumulated at
every physics step. :func:`attempt_contacts` names each by what touched (``link``, ``hand``,
``held_fruit``) and what was touched, with the fruit split into the attempt's ``target`` and
``other_fruit``; e.g. ``hand→branch``. A count is of pairs (one FR3 body or the held fruit
against one world geom) that touched at least once during the attempt.

Expected in a good pick: ``hand→target`` (the grasp) and ``held_fruit→bin`` (the place). The
issue's criteria are on the others: zero ``link→branch``, ``hand→branch``, ``link→trunk``,
``hand→trunk``, and few knocked-off fruit.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

EXPECTED = frozenset({"hand→target", "held_fruit→bin"})
COLLISIONS = ("link→branch", "hand→branch", "link→trunk", "hand→trunk")


def attempt_contacts(log: dict, target: int) -> list[dict]:
    """The contact log's pairs (``Mocap.contact_log``) with ``cls``, e.g. ``hand→branch``."""
    out = []
    for c in log.get("contacts", []):
        touched = c["touched"]
        if touched == "fruit":
            touched = "target" if c["touched_geom"] == f"fruit{target}" else "other_fruit"
        out.append({**c, "cls": f"{c['toucher']}→{touched}"})
    return out


def contact_summary(records: list[dict]) -> dict:
    """Over records: ``pairs`` per class, ``attempts`` with each class, and the attempts with
    any collision of ``COLLISIONS``."""
    pairs: Counter = Counter()
    attempts: Counter = Counter()
    collided = 0
    for r in records:
        classes = [c["cls"] for c in r.get("contacts", [])]
        pairs.update(classes)
        attempts.update(set(classes))
        collided += any(c in COLLISIONS for c in classes)
    return {
        "pairs": dict(sorted(pairs.items())),
        "attempts": dict(sorted(attempts.items())),
        "attempts_with_collision": collided,
    }


def report_markdown(result: dict) -> str:
    lines = [
        f"# Harvest trial — {result['positions']} positions × {result['attempts_per_position']} "
        "attempts",
        "",
        "| method | success | paper | cycle (robot s, median) | wall s | loc. error mm (median) "
        "| outcomes |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in result["methods"].items():
        paper = f"{m['paper_success_rate']:.1%}" if m["paper_success_rate"] else "–"
        cyc = f"{m['cycle_time_s_median']:.2f}" if m["cycle_time_s_median"] else "–"
        wall = f"{m['wall_time_s_median']:.2f}" if m["wall_time_s_median"] else "–"
        err = m["localisation_error_mm_median"]
        err_s = f"{err:.1f}" if err is not None else "–"
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(m["outcomes"].items()))
        lines.append(
            f"| {name} | {m['successes']}/{m['attempts']} ({m['success_rate']:.1%}) | {paper} "
            f"| {cyc} | {wall} | {err_s} | {outcomes} |"
        )
    lines += ["", *_attempt_table(result)]
    lines += ["", f"Refused motions (planner): {result['refusals'] or 'none'}", ""]
    lines += [
        f"{name}: {m['knocked_off']} other fruit knocked off; {m.get('deferred', 0)} picked "
        "after the others (the way in brushed another fruit)"
        for name, m in result["methods"].items()
    ]
    lines += ["", *_contact_table(result)]
    if result.get("rig_physics"):
        rates = ", ".join(
            f"world {w['world']}: {w['physics_hz']:.0f} Hz, {w['overruns']} overruns"
            for w in result["rig_physics"]
        )
        lines += ["", f"Rig physics loop (1 kHz wanted; contact log on): {rates}"]
    return "\n".join(lines) + "\n"


def _attempt_table(result: dict) -> list[str]:
    """Per method: the guard's detour planning per attempt, the views, the error by axis."""

    def num(v: float | None, fmt: str = "{:.1f}") -> str:
        return "–" if v is None else fmt.format(v)

    lines = [
        f"First view: {result.get('observe', 'approach')}",
        "",
        "| method | detour planning ms (median / p95) | views per attempt | G error x / y / z mm "
        "(median) |",
        "|---|---|---|---|",
    ]
    for name, m in result["methods"].items():
        xyz = m.get("error_xyz_mm_median")
        lines.append(
            f"| {name} | {num(m.get('detour_planning_ms_median'))} / "
            f"{num(m.get('detour_planning_ms_p95'))} | {num(m.get('views_mean'), '{:.2f}')} | "
            + ("–" if xyz is None else " / ".join(f"{v:.1f}" for v in xyz))
            + " |"
        )
    return lines


def _contact_table(result: dict) -> list[str]:
    methods = {n: m["contacts"] for n, m in result["methods"].items() if "contacts" in m}
    if not methods:
        return []
    classes = sorted({c for s in methods.values() for c in s["pairs"]} | set(COLLISIONS))
    lines = [
        "## Contacts (the rig's log of every physics step)",
        "",
        "Pairs touched (attempts with that contact); ✱ a collision the issue wants at zero, "
        "· expected in a pick.",
        "",
        "| contact | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for cls in classes:
        mark = " ✱" if cls in COLLISIONS else " ·" if cls in EXPECTED else ""
        cells = [
            f"{s['pairs'].get(cls, 0)} ({s['attempts'].get(cls, 0)})" for s in methods.values()
        ]
        lines.append(f"| {cls}{mark} | " + " | ".join(cells) + " |")
    lines.append(
        "| attempts with a ✱ collision | "
        + " | ".join(str(s["attempts_with_collision"]) for s in methods.values())
        + " |"
    )
    return lines


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["methods"])
    ours = [result["methods"][n]["success_rate"] * 100 for n in names]
    paper = [(result["methods"][n]["paper_success_rate"] or np.nan) * 100 for n in names]
    x = np.arange(len(names))
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(16, 4.5))
    a1.bar(x - 0.2, ours, 0.4, label="pickpoint (sim)")
    a1.bar(x + 0.2, paper, 0.4, label="paper")
    a1.set_xticks(x, names, rotation=20)
    a1.set_ylabel("success rate (%)")
    a1.set_ylim(0, 105)
    a1.axhline(95, color="k", ls="--", lw=0.8)
    a1.legend()
    errs = [
        [e for r in result["methods"][n]["records"] for e in r["localisation_error_mm"]]
        for n in names
    ]
    a2.boxplot([e or [np.nan] for e in errs], tick_labels=names)
    a2.set_ylabel("localisation error at each attempt (mm)")
    a2.tick_params(axis="x", rotation=20)
    _plot_contacts(a3, result, names)
    fig.suptitle(
        f"Harvest trial: {result['positions']} positions × "
        f"{result['attempts_per_position']} attempts"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _plot_contacts(ax: object, result: dict, names: list[str]) -> None:
    """Attempts with each unexpected contact class, and knocked-off fruit, per method."""
    summaries = {n: result["methods"][n].get("contacts", {"attempts": {}}) for n in names}
    classes = sorted(
        {c for s in summaries.values() for c in s["attempts"] if c not in EXPECTED}
        | set(COLLISIONS)
    )
    rows = [*classes, "fruit knocked off"]
    y = np.arange(len(rows))
    h = 0.8 / max(len(names), 1)
    for i, n in enumerate(names):
        counts = [summaries[n]["attempts"].get(c, 0) for c in classes]
        counts.append(result["methods"][n]["knocked_off"])
        ax.barh(y + i * h, counts, h, label=n)
    ax.set_yticks(y + h * (len(names) - 1) / 2, rows)
    ax.invert_yaxis()
    ax.set_xlabel("attempts with the contact (knock-offs: fruit)")
    ax.set_title("what the robot touched\n(the grasp and the place left out)", fontsize=10)
    ax.legend(fontsize=8)
