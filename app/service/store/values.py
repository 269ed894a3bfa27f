"""Values the store checks and derives: 3-vectors in metres, aware times, an attempt's error."""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence

import numpy as np

from app.service.store.models import Attempt


def set_points(
    row: Attempt,
    g_v: tuple[float, float, float] | None,
    t_v: tuple[float, float, float] | None,
) -> None:
    if g_v is not None:
        row.g_x, row.g_y, row.g_z = g_v
    if t_v is not None:
        row.truth_x, row.truth_y, row.truth_z = t_v
    if g_v is not None and t_v is not None:
        row.error_mm = float(np.linalg.norm(np.subtract(g_v, t_v)) * 1e3)


def aware_db(t: dt.datetime) -> dt.datetime:
    """A stored time (UTC; SQLite may hand it back naive)."""
    return t if t.tzinfo is not None else t.replace(tzinfo=dt.UTC)


def aware(t: dt.datetime | None, name: str) -> dt.datetime | None:
    if t is not None and t.tzinfo is None:
        raise ValueError(f"{name} is a naive datetime ({t.isoformat()}); give it a time zone")
    return t


def vec3(v: Sequence[float] | None, name: str) -> tuple[float, float, float] | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite coordinates in metres, got {a.tolist()}")
    return float(a[0]), float(a[1]), float(a[2])
