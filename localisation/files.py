"""Writing files so that no reader ever sees half of one: through a temporary file in the same
folder, renamed into place."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically (see :func:`atomic_write`)."""
    raw = data.encode() if isinstance(data, str) else data
    atomic_write(path, lambda f: f.write(raw))


def atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """Write through ``write(binary_file)`` to a temporary file in the same folder, then
    rename it into place: no reader ever sees half a file, and on failure the old file (if
    any) is untouched and the temporary one removed. The file gets the mode ``open`` would
    give it (a replaced file keeps its own), not the temporary file's owner-only one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    """The process's umask, read without changing it (Linux), else by setting it back."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
