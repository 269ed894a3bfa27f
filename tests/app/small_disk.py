"""A small disk for the recording tests: a real tmpfs of ``size_mb`` where this process may
mount one (root), else the folder's free space as such a disk would report it (what the disk
rules read, through ``shutil.disk_usage``), with ``kind`` saying which."""

from __future__ import annotations

import contextlib
import shutil
import subprocess
from pathlib import Path


@contextlib.contextmanager
def small_disk(folder: Path, size_mb: int, monkeypatch):
    """Yields ``(folder, kind)``, kind ``"tmpfs"`` or ``"simulated"``."""
    folder.mkdir(parents=True, exist_ok=True)
    mount = ["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(folder)]
    try:
        mounted = subprocess.run(mount, capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        mounted = False
    if mounted:
        try:
            yield folder, "tmpfs"
        finally:
            subprocess.run(["umount", "-l", str(folder)], capture_output=True, timeout=30)
        return
    real, total, root = shutil.disk_usage, size_mb << 20, folder.resolve()

    def usage(path):
        if not Path(path).resolve().is_relative_to(root):
            return real(path)
        used = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
        return shutil._ntuple_diskusage(total, used, max(0, total - used))

    monkeypatch.setattr(shutil, "disk_usage", usage)
    yield folder, "simulated"
