"""The paper's experiment (Sec. IV, Table I): every localiser on held-out fruit poses.

The data are split 80/20 as in the paper, repeated over K seeded splits; learners are fitted
on each training part, and every method is scored on the same test part: per-axis mean
absolute error and the mean Euclidean distance (MED) to the motion-capture centre, in mm,
then mean and spread across splits. The paper's MED is reported beside each row. A method whose
G carries a covariance (``shape_fit``) is also scored on it: the fraction of test centres
inside its 95 % region (``coverage_95``, over every split's test points).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from localisation.learners import LEARNERS, LearnedLocaliser
from localisation.localisers import GEOMETRIC, Located
from localisation.observation import Observation
from localisation.uncertainty import inside_95

log = logging.getLogger(__name__)

# Table I of the paper, MED on the test points, mm.
PAPER_MED_MM = {
    "lr": 4.46,
    "dt": 19.11,
    "svr": 4.48,
    "mlp": 10.23,
    "adaboost": 4.40,
    "bagging_dt": 10.31,
    "bagging_lr": 4.42,
    "rf": 11.43,
    "vr": 5.70,
    "gb": 11.82,
    "sr": 5.33,
    "analytical": 14.25,
    "eye_in_hand": 24.02,
}
METHODS = (*GEOMETRIC, *LEARNERS)


def split_indices(n: int, seed: int, test_fraction: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    n_test = max(1, round(n * test_fraction))
    return order[n_test:], order[:n_test]


def evaluate(
    observations: Sequence[Observation],
    g_true: np.ndarray,
    *,
    methods: Sequence[str] = METHODS,
    splits: int = 20,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    n_jobs: int = -1,
) -> dict:
    """Scores of every method over ``splits`` seeded 80/20 splits (see the module docstring);
    the splits run in ``n_jobs`` processes (all cores by default)."""
    n = len(observations)
    if n < 10:
        raise ValueError(f"need at least 10 samples for an 80/20 split, got {n}")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; methods: {', '.join(METHODS)}")
    g_true = np.asarray(g_true, dtype=np.float64)
    from joblib import Parallel, delayed

    jobs = Parallel(n_jobs=n_jobs, return_as="generator")(
        delayed(_score_split)(observations, g_true, methods, seed + k) for k in range(splits)
    )
    per_split: dict[str, list[dict]] = {m: [] for m in methods}
    for k, rows in enumerate(jobs):
        for m in methods:
            per_split[m].append(rows[m])
        if progress:
            progress(k + 1, splits)
    out = {"n_samples": n, "splits": splits, "test_fraction": 0.2, "methods": {}}
    for m, rows in per_split.items():
        meds = np.array([r["med_mm"] for r in rows])
        inside = np.concatenate([r["inside_95"] for r in rows])
        out["methods"][m] = {
            "mae_mm": np.nanmean([r["mae_mm"] for r in rows], axis=0).round(3).tolist(),
            "med_mm": round(float(np.nanmean(meds)), 3),
            "med_mm_sd": round(float(np.nanstd(meds)), 3),
            "failures": int(sum(r["failures"] for r in rows)),
            "paper_med_mm": PAPER_MED_MM.get(m),
            "test_errors_mm": np.concatenate([r["errors_mm"] for r in rows]).round(3).tolist(),
        }
        if len(inside):
            out["methods"][m]["coverage_95"] = round(float(inside.mean()), 4)
    return out


def _score_split(
    observations: Sequence[Observation],
    g_true: np.ndarray,
    methods: Sequence[str],
    split_seed: int,
) -> dict[str, dict]:
    train, test = split_indices(len(observations), split_seed)
    rows = {}
    for m in methods:
        if m in GEOMETRIC:
            loc = GEOMETRIC[m]()
        else:
            loc = LearnedLocaliser(m, seed=split_seed).fit(
                [observations[i] for i in train], g_true[train]
            )
        errs, inside, failures = [], [], 0
        for i in test:
            res = loc.locate(observations[i])
            if isinstance(res, Located):
                errs.append(res.g - g_true[i])
                if res.covariance is not None:
                    inside.append(inside_95(errs[-1], res.covariance))
            else:
                failures += 1
        e = np.abs(np.array(errs)) * 1e3 if errs else np.full((1, 3), np.nan)
        rows[m] = {
            "mae_mm": e.mean(axis=0),
            "med_mm": float(np.linalg.norm(e, axis=1).mean()),
            "failures": failures,
            "errors_mm": np.linalg.norm(e, axis=1),
            "inside_95": np.array(inside, dtype=bool),
        }
    return rows


def report_markdown(result: dict, title: str = "Localisation error") -> str:
    """Table I regenerated: one row per method, best first, the paper's MED beside."""
    lines = [
        f"# {title}",
        "",
        f"{result['n_samples']} samples, {result['splits']} seeded 80/20 splits; errors in mm "
        "(mean over splits ± standard deviation across splits).",
        "",
        "| method | MAE x | MAE y | MAE z | MED | ± | paper MED | failures |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    rows = sorted(result["methods"].items(), key=lambda kv: kv[1]["med_mm"])
    for name, r in rows:
        paper = "" if r["paper_med_mm"] is None else f"{r['paper_med_mm']:.2f}"
        x, y, z = r["mae_mm"]
        lines.append(
            f"| {name} | {x:.2f} | {y:.2f} | {z:.2f} | {r['med_mm']:.2f} | {r['med_mm_sd']:.2f} "
            f"| {paper} | {r['failures']} |"
        )
    for name, r in rows:
        if "coverage_95" in r:
            lines.append(
                f"\n`{name}`: {r['coverage_95']:.1%} of the test centres inside its 95 % region."
            )
    return "\n".join(lines) + "\n"


def plot(result: dict, path: str | Path, title: str = "Localisation error (MED)") -> None:
    """Bar chart of MED per method with the spread across splits and the paper's values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(result["methods"].items(), key=lambda kv: kv[1]["med_mm"])
    names = [n for n, _ in rows]
    med = [r["med_mm"] for _, r in rows]
    sd = [r["med_mm_sd"] for _, r in rows]
    fig, ax = plt.subplots(figsize=(10, 4.5), dpi=110)
    ax.bar(names, med, yerr=sd, color="#e8841a", capsize=3, label="this cell")
    px = [i for i, n in enumerate(names) if PAPER_MED_MM.get(n) is not None]
    ax.scatter(
        px,
        [PAPER_MED_MM[names[i]] for i in px],
        color="k",
        marker="_",
        s=300,
        zorder=3,
        label="paper (Table I)",
    )
    ax.set_ylabel("mean Euclidean distance to G (mm)")
    ax.set_title(f"{title} — {result['n_samples']} samples, {result['splits']} splits")
    ax.tick_params(axis="x", rotation=45)
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
