"""Writing result files so that no reader ever sees half of one."""

from __future__ import annotations

from pathlib import Path

from localisation.dataset import atomic_write


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and
    ``os.replace``; on failure the old file (if any) is untouched."""
    raw = data.encode() if isinstance(data, str) else data
    atomic_write(path, lambda f: f.write(raw))
