"""Calibration files: what a calibration run found, stored as JSON, and the cell's calibration
assembled from the newest ones.

A file holds one transform (``T_flange_eih`` for ``eye_in_hand``, ``T_base_fix`` for ``fixed``)
with the method, its residuals, the date, the poses it was computed from and how every method
compared. Files are written atomically (no half-written calibration is ever read).
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from localisation import geometry as g

log = logging.getLogger(__name__)

Kind = Literal["eye_in_hand", "fixed"]
TRANSFORM_NAME = {"eye_in_hand": "T_flange_eih", "fixed": "T_base_fix"}
FORMAT_VERSION = 1
NOMINAL_SOURCE = "scenario nominal (uncalibrated)"


class CalibrationFileError(ValueError):
    """A calibration file is missing, unreadable or not a calibration."""


@dataclass(frozen=True)
class Calibration:
    """What perception believes about the cameras' mounting."""

    T_base_fix: np.ndarray
    T_flange_eih: np.ndarray
    source: str  # e.g. "scenario nominal (uncalibrated)" or the calibration files


@dataclass
class CalibrationRecord:
    kind: Kind
    T: np.ndarray
    method: str
    residuals: dict[str, float]
    poses: list[dict[str, Any]] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)  # methods compared, board, rig, ...
    created: str = field(default_factory=lambda: dt.datetime.now(dt.UTC).isoformat())
    path: Path | None = None

    @property
    def transform_name(self) -> str:
        return TRANSFORM_NAME[self.kind]

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT_VERSION,
            "kind": self.kind,
            "transform": self.transform_name,
            "T": np.asarray(self.T).tolist(),
            "method": self.method,
            "residuals": self.residuals,
            "created": self.created,
            "poses": self.poses,
            "details": self.details,
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        tmp.write_text(json.dumps(self.to_json(), indent=1))
        tmp.replace(path)
        self.path = path
        return path


def load_record(path: str | Path) -> CalibrationRecord:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationFileError(f"calibration file {path} does not exist") from None
    except (OSError, json.JSONDecodeError) as e:
        raise CalibrationFileError(f"calibration file {path} is not readable JSON: {e}") from None
    if not isinstance(data, dict) or data.get("kind") not in TRANSFORM_NAME:
        raise CalibrationFileError(f"{path}: not a calibration file (no 'kind' of {KINDS})")
    try:
        T = np.asarray(data["T"], dtype=np.float64)
        record = CalibrationRecord(
            kind=data["kind"],
            T=T,
            method=str(data["method"]),
            residuals=dict(data.get("residuals", {})),
            poses=list(data.get("poses", [])),
            details=dict(data.get("details", {})),
            created=str(data["created"]),
            path=path,
        )
        dt.datetime.fromisoformat(record.created)
    except (KeyError, TypeError, ValueError) as e:
        raise CalibrationFileError(f"{path}: malformed calibration ({e})") from None
    if T.shape != (4, 4) or not g.is_rigid(T, tol=1e-6):
        raise CalibrationFileError(f"{path}: 'T' is not a rigid 4×4 transform")
    return record


KINDS = tuple(TRANSFORM_NAME)


def latest_records(directory: str | Path) -> dict[str, CalibrationRecord]:
    """The newest valid record of each kind in ``directory`` (by its ``created`` date);
    unreadable files are logged and skipped."""
    best: dict[str, CalibrationRecord] = {}
    d = Path(directory)
    if not d.is_dir():
        return best
    for p in sorted(d.glob("*.json")):
        try:
            r = load_record(p)
        except CalibrationFileError as e:
            log.warning("ignoring %s", e)
            continue
        if r.kind not in best or r.created > best[r.kind].created:
            best[r.kind] = r
    return best


def assemble(
    nominal: Calibration,
    eye_in_hand: CalibrationRecord | None = None,
    fixed: CalibrationRecord | None = None,
) -> Calibration:
    """The cell's calibration: calibrated transforms where there are records, ``nominal``
    for the others; ``source`` names what was used."""
    if eye_in_hand is None and fixed is None:
        return nominal
    parts = []
    T_eih, T_fix = nominal.T_flange_eih, nominal.T_base_fix
    if eye_in_hand is not None:
        T_eih = eye_in_hand.T
        parts.append(
            f"eye-in-hand {eye_in_hand.path or eye_in_hand.method} ({eye_in_hand.created})"
        )
    else:
        parts.append(f"eye-in-hand: {nominal.source}")
    if fixed is not None:
        T_fix = fixed.T
        parts.append(f"fixed {_name(fixed)}")
    else:
        parts.append(f"fixed: {nominal.source}")
    return Calibration(T_fix, T_eih, "; ".join(parts))


def _name(r: CalibrationRecord) -> str:
    return f"{r.path or r.method} ({r.created})"


def load_calibration(directory: str | Path, nominal: Calibration) -> Calibration:
    """The newest calibration of each camera in ``directory``, falling back on ``nominal``."""
    latest = latest_records(directory)
    cal = assemble(nominal, latest.get("eye_in_hand"), latest.get("fixed"))
    log.info("calibration in use: %s", cal.source)
    return cal
