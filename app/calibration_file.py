"""Calibrations on disk: the JSON files in the calibration folder the service starts from.

A file holds ``T_base_fix`` (the fixed camera's extrinsics) and ``T_flange_eih`` (the hand-eye
transform), each a 4×4 list of rows in metres, an optional ``calibrated_at`` (ISO 8601 with a
zone) and ``source`` (how it was made), and any further fields (kept as metadata). The service
uses the newest ``*.json`` in the folder (by modification time); without one, the simulated rig
uses the scenario's nominal mounting and a real rig refuses to start.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from localisation.geometry import is_rigid

from .cell import Calibration


class CalibrationFileError(ValueError):
    """A calibration file is missing a field or holds an impossible transform."""


@dataclass(frozen=True)
class CalibrationInfo:
    """The calibration the runtime uses, with when it was made (None: unknown/nominal)."""

    calibration: Calibration
    calibrated_at: dt.datetime | None = None
    path: Path | None = None
    meta: dict = field(default_factory=dict)


def latest_calibration(folder: Path) -> CalibrationInfo | None:
    """The newest calibration file in ``folder``, or None when there is none."""
    files = sorted(Path(folder).glob("*.json"), key=lambda p: p.stat().st_mtime)
    return read_calibration(files[-1]) if files else None


def read_calibration(path: Path) -> CalibrationInfo:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CalibrationFileError(f"cannot read calibration {path}: {e}") from e
    if not isinstance(data, dict):
        raise CalibrationFileError(f"{path}: expected a JSON object")
    T = {}
    for name in ("T_base_fix", "T_flange_eih"):
        if name not in data:
            raise CalibrationFileError(f"{path}: no {name}")
        try:
            T[name] = np.asarray(data.pop(name), dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise CalibrationFileError(f"{path}: {name} is not a 4×4 array of numbers") from e
        if T[name].shape != (4, 4) or not is_rigid(T[name], tol=1e-4):
            raise CalibrationFileError(f"{path}: {name} is not a rigid 4×4 transform")
    when = data.pop("calibrated_at", None)
    if when is not None:
        try:
            when = dt.datetime.fromisoformat(when)
        except (TypeError, ValueError) as e:
            raise CalibrationFileError(f"{path}: calibrated_at {when!r} is not ISO 8601") from e
        if when.tzinfo is None:
            raise CalibrationFileError(f"{path}: calibrated_at {when!r} has no time zone")
    source = f"{data.pop('source', 'calibration file')} ({Path(path).name})"
    cal = Calibration(T["T_base_fix"], T["T_flange_eih"], source)
    return CalibrationInfo(cal, when, Path(path), data)


def write_calibration(
    folder: Path,
    name: str,
    *,
    T_base_fix: np.ndarray,
    T_flange_eih: np.ndarray,
    source: str,
    calibrated_at: dt.datetime | None = None,
    **meta,
) -> Path:
    """Write ``<folder>/<name>.json`` atomically (what a calibration command calls)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    data = {
        "T_base_fix": np.asarray(T_base_fix, dtype=float).tolist(),
        "T_flange_eih": np.asarray(T_flange_eih, dtype=float).tolist(),
        "source": source,
        "calibrated_at": (calibrated_at or dt.datetime.now(dt.UTC)).isoformat(),
        **meta,
    }
    path = folder / f"{name}.json"
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
    os.replace(tmp, path)
    return path
