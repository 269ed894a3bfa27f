"""The runs behind the README's results: for each figure, the ``pickpoint`` commands that
produce its raw outputs, and the file each one leaves (a run whose output is there is skipped,
so that an interrupted regeneration resumes where it stopped).

Data go under ``data/`` and raw outputs under ``results/`` (both ignored by git); only the
figures drawn from them (:mod:`app.commands.results.figures`) go to ``docs/results/``.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path

# every shipped scenario; the default one's data set and evaluation are the table's
SCENARIOS = ("default", "small_fruit", "large_fruit", "ellipsoid", "occluded", "dense")
CALIBRATIONS = ("nominal", "calibrated")


@dataclass(frozen=True)
class Run:
    """One command: its arguments after ``pickpoint``, the file it leaves when done, and the
    folder it writes into (which must not hold an unfinished run of it when it starts)."""

    argv: tuple[str, ...]
    output: Path
    folder: Path | None = None

    def line(self) -> str:
        return "pickpoint " + " ".join(self.argv)

    def done(self) -> bool:
        """The output is there, and (a JSON that says whether it is complete) complete."""
        if not self.output.is_file():
            return False
        if self.output.suffix == ".json":
            with contextlib.suppress(ValueError, AttributeError):
                return json.loads(self.output.read_text()).get("complete", True) is not False
        return True


@dataclass(frozen=True)
class Plan:
    """Where things go and how big the runs are (the paper's sizes by default)."""

    seeds: tuple[int, ...] = (0, 9001)  # the default scenario's own seed, then an unseen one
    detector_seeds: tuple[int, ...] = (2, 9001)  # the held-out set's seed, then an unseen one
    poses: int = 48
    scenario_poses: int = 48
    positions: int = 27
    attempts: int = 3
    detector_images: int = 60  # per scenario, as the held-out set
    reexpress: tuple[int, ...] = ()  # seeds whose nominal table re-expresses the calibrated data
    host: str = "127.0.0.61"  # the rigs these runs start, apart from a cell on 127.0.0.1
    data: Path = Path("data")
    results: Path = Path("results")
    docs: Path = Path("docs/results")
    record: bool = False

    @property
    def calibration(self) -> Path:
        return self.data / "calibration"

    def rig(self) -> tuple[str, ...]:
        return ("--host", self.host, "--record" if self.record else "--no-record")


def calibration(plan: Plan) -> list[Run]:
    eih, fixed = plan.calibration / "eih.json", plan.calibration / "fixed.json"
    return [
        Run(("calibrate", "eye-in-hand", *plan.rig(), "--out", str(eih)), eih),
        Run(("calibrate", "fixed", *plan.rig(), "--eih", str(eih), "--out", str(fixed)), fixed),
    ]


def table(plan: Plan) -> list[Run]:
    """Per seed, a nominal and a calibrated collection, each scored; for a seed in
    ``plan.reexpress``, the nominal table scores the calibrated collection re-expressed with
    the nominal mounting (the same images and detections) instead of a collection of its own."""
    runs = []
    for seed in plan.seeds:
        own = [c for c in CALIBRATIONS if c == "calibrated" or seed not in plan.reexpress]
        for cal in own:
            data = plan.data / f"default-s{seed}-{cal}"
            using = ("--calibration", str(plan.calibration)) if cal == "calibrated" else ()
            runs.append(
                Run(
                    ("collect", *plan.rig(), "--seed", str(seed), "--poses", str(plan.poses))
                    + using
                    + ("--out", str(data)),
                    data / "metadata.json",
                    data,
                )
            )
            runs.append(_evaluate(data, plan.results / f"table-s{seed}-{cal}"))
        if seed in plan.reexpress:
            data = plan.data / f"default-s{seed}-calibrated"
            out = plan.results / f"table-s{seed}-nominal"
            runs.append(_evaluate(data, out, ("--as-calibrated", "nominal")))
    return runs


def trial(plan: Plan) -> list[Run]:
    return [
        Run(
            (
                "trial",
                *plan.rig(),
                "--seed",
                str(seed),
                "--positions",
                str(plan.positions),
                "--attempts",
                str(plan.attempts),
                "--methods",
                "eye_in_hand,analytical,adaboost,sphere_fit",
                "--calibration",
                str(plan.calibration),
                "--json",
                str(out.with_suffix(".json")),
                "--report",
                str(out.with_suffix(".md")),
            ),
            out.with_suffix(".png"),  # written last, after the complete JSON
        )
        for seed in plan.seeds
        for out in [plan.results / f"trial-s{seed}-x{plan.attempts}"]
    ]


def detector(plan: Plan) -> list[Run]:
    runs = []
    for seed in plan.detector_seeds:
        data = plan.data / f"detector-s{seed}"
        out = plan.results / f"detector-s{seed}.json"
        runs += [
            Run(
                ("render-dataset", "--out", str(data), "--images", str(plan.detector_images))
                + ("--seed", str(seed)),
                data / "dataset.json",
                data,
            ),
            Run(
                ("bench", "detector", "--data", str(data), "--json", str(out))
                + ("--plot", str(out.with_suffix(".png"))),
                out,
            ),
        ]
    return runs


def scenarios(plan: Plan) -> list[Run]:
    """Each shipped scenario collected calibrated and evaluated at every seed of
    ``plan.seeds``: the tuned-on seed's first, then the unseen ones (the default scenario's
    runs are the table's own, done once)."""
    runs = []
    for seed in plan.seeds:
        for name in SCENARIOS:
            data = scenario_data(plan, name, seed)
            which = () if name == "default" else ("--scenario", name)
            runs.append(
                Run(
                    ("collect", *plan.rig(), *which, "--seed", str(seed))
                    + ("--poses", str(plan.poses if name == "default" else plan.scenario_poses))
                    + ("--calibration", str(plan.calibration), "--out", str(data)),
                    data / "metadata.json",
                    data,
                )
            )
            runs.append(_evaluate(data, scenario_result(plan, name, seed)))
    return runs


def scenario_data(plan: Plan, name: str, seed: int | None = None) -> Path:
    """A scenario's calibrated data set at ``seed`` (default: the tuned-on seed)."""
    seed = plan.seeds[0] if seed is None else seed
    return plan.data / f"{name}-s{seed}-calibrated"


def scenario_result(plan: Plan, name: str, seed: int | None = None) -> Path:
    """The evaluation's outputs, less the suffix (``.json``, ``.md``, ``.png``); the default
    scenario's are the table's, and the tuned-on seed's keep their unsuffixed names."""
    seed = plan.seeds[0] if seed is None else seed
    if name == "default":
        return plan.results / f"table-s{seed}-calibrated"
    if seed == plan.seeds[0]:
        return plan.results / f"scenario-{name}-calibrated"
    return plan.results / f"scenario-{name}-s{seed}-calibrated"


def performance(plan: Plan) -> list[Run]:
    out = plan.results
    return [
        Run(
            ("bench", "perception", "--host", plan.host, "--port", "1340", "-n", "300")
            + ("--json", str(out / "bench-perception.json")),
            out / "bench-perception.json",
        ),
        Run(
            ("bench", "learners", "-n", "1000", "--json", str(out / "bench-learners.json")),
            out / "bench-learners.json",
        ),
        Run(
            ("bench", "ik", "-n", "1000", "--json", str(out / "bench-ik.json")),
            out / "bench-ik.json",
        ),
    ]


def _evaluate(data: Path, out: Path, extra: tuple[str, ...] = ()) -> Run:
    return Run(
        ("evaluate", "--data", str(data), *extra, "--json", str(out.with_suffix(".json")))
        + ("--report", str(out.with_suffix(".md")), "--plot", str(out.with_suffix(".png"))),
        out.with_suffix(".png"),
    )


def calibration_error(plan: Plan) -> list[Run]:
    """The table's calibrated collection at the tuned-on seed (skipped when there), then the
    sweep of calibration errors over it."""
    data, out = scenario_data(plan, "default"), calibration_error_result(plan)
    collect = [r for r in table(plan) if r.output == data / "metadata.json"]
    return [*collect, Run(("calibration-error", "--data", str(data), "--json", str(out)), out)]


def calibration_error_result(plan: Plan) -> Path:
    """The calibration-error sweep's JSON."""
    return plan.results / "calibration-error.json"


# In the order they run: the calibration first (the calibrated runs use it), then the
# project's priorities.
STEPS = {
    "calibration": calibration,
    "table": table,
    "trial": trial,
    "detector": detector,
    "scenarios": scenarios,
    "calibration-error": calibration_error,
    "performance": performance,
}
