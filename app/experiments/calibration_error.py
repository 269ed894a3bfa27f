"""How the localisation error grows with the calibration error the cell starts with.

A calibrated data set is scored as a cell whose calibrations are off would have perceived it:
the same images, detections and depths, every point and camera pose re-expressed
(:func:`localisation.dataset.with_extrinsics`) through a fixed-camera pose and a hand-eye
transform each moved by a known error, in a random direction, in the camera's own frame (a
rotation about the camera's centre, a shift of it). Both cameras get an error of the same
size, drawn independently; each size is drawn ``draws`` times. Rotation and translation are
swept one at a time, the other held at zero.

The learners are trained on the data as perceived with the wrong calibration (in each split's
training part), as a user would train them on a cell calibrated that way: a constant error is
what they can learn away, the geometric methods cannot.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from localisation import geometry as g
from localisation.dataset import with_extrinsics
from localisation.evaluation import evaluate
from localisation.observation import Observation

log = logging.getLogger(__name__)

ROTATIONS_DEG = (0.0, 0.1, 0.2, 0.5, 1.0, 2.0)
TRANSLATIONS_MM = (0.0, 1.0, 2.0, 5.0, 10.0)
METHODS = ("shape_fit", "sphere_fit", "analytical_ray", "eye_in_hand_ray", "lr", "adaboost")


@dataclass(frozen=True)
class Level:
    """One calibration error: both cameras' poses off by ``rotation_deg`` and
    ``translation_mm``, each in a direction of its own."""

    rotation_deg: float
    translation_mm: float


CALIBRATED = Level(0.0, 0.0)  # the data as collected: drawn once
SWEEPS = {  # a sweep's key, and the key held at zero
    "rotation": ("rotation_deg", "translation_mm"),
    "translation": ("translation_mm", "rotation_deg"),
}


def sweep_rows(result: dict, sweep: str) -> tuple[str, list[dict]]:
    """``sweep``'s key and the result's rows along it (the other error at zero), in order."""
    key, other = SWEEPS[sweep]
    return key, sorted((r for r in result["levels"] if r[other] == 0), key=lambda r: r[key])


def error_transform(
    rotation_deg: float, translation_mm: float, rng: np.random.Generator
) -> np.ndarray:
    """A 4×4 of the given rotation angle and shift, about and along random unit axes."""
    axis = rng.normal(size=3)
    shift = rng.normal(size=3)
    T = np.eye(4)
    T[:3, :3] = g.rotvec_to_matrix(axis / np.linalg.norm(axis) * math.radians(rotation_deg))
    T[:3, 3] = shift / np.linalg.norm(shift) * translation_mm * 1e-3
    return T


def miscalibrated(
    observations: Sequence[Observation], meta: dict, level: Level, rng: np.random.Generator
) -> list[Observation]:
    """The observations as a cell whose calibrations are off by ``level`` perceived them."""
    was_fix = np.asarray(meta["T_base_fix_calibration"], dtype=np.float64)
    was_eih = np.asarray(meta["T_flange_eih_calibration"], dtype=np.float64)
    fix = was_fix @ error_transform(level.rotation_deg, level.translation_mm, rng)
    eih = was_eih @ error_transform(level.rotation_deg, level.translation_mm, rng)
    return [with_extrinsics(o, was_fix, fix, was_eih, eih) for o in observations]


def levels(
    rotations_deg: Sequence[float] = ROTATIONS_DEG,
    translations_mm: Sequence[float] = TRANSLATIONS_MM,
) -> list[Level]:
    """The two sweeps, sharing the zero-error level."""
    out = [CALIBRATED]
    out += [Level(float(r), 0.0) for r in rotations_deg if r > 0]
    out += [Level(0.0, float(t)) for t in translations_mm if t > 0]
    return out


def sensitivity(
    observations: Sequence[Observation],
    g_true: np.ndarray,
    meta: dict,
    *,
    methods: Sequence[str] = METHODS,
    sweep: Sequence[Level] | None = None,
    draws: int = 4,
    splits: int = 5,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Per level, each method's MED (mm) for each draw of the error (see the module
    docstring): ``{"levels": [{"rotation_deg", "translation_mm", "med_mm": {m: [...]}}]}``."""
    sweep = levels() if sweep is None else list(sweep)
    n_draws = [1 if level == CALIBRATED else draws for level in sweep]
    rows, total, k = [], sum(n_draws), 0
    for i, level in enumerate(sweep):
        meds: dict[str, list[float]] = {m: [] for m in methods}
        for d in range(n_draws[i]):
            rng = np.random.default_rng([seed, i, d])
            obs = miscalibrated(observations, meta, level, rng)
            result = evaluate(obs, g_true, methods=methods, splits=splits, seed=seed)
            for m in methods:
                meds[m].append(result["methods"][m]["med_mm"])
            k += 1
            if progress:
                progress(k, total)
        rows.append(
            {
                "rotation_deg": level.rotation_deg,
                "translation_mm": level.translation_mm,
                "med_mm": meds,
            }
        )
    return {
        "n_samples": len(observations),
        "draws": draws,
        "splits": splits,
        "scenario": meta.get("scenario"),
        "calibration": meta.get("calibration"),
        "levels": rows,
    }


def tolerance(result: dict, method: str, sweep: str, target_mm: float) -> float | None:
    """The largest error of ``sweep`` ("rotation", deg, or "translation", mm) at which
    ``method``'s worst draw stays within ``target_mm``, going up from zero; None if even the
    calibrated data does not."""
    key, rows = sweep_rows(result, sweep)
    best = None
    for row in rows:
        if max(row["med_mm"][method]) > target_mm:
            break
        best = row[key]
    return best
