"""``pickpoint bench perception --baseline REV``: this code's perception cycle and an older
revision's on the same frames, in one run.

Each side is a child process (:mod:`app.commands.bench.perception_child`) in its own checkout
(this one; REV's from a ``git worktree``, as ``bench service`` runs its old service:
:func:`app.commands.bench.served.worktree`), both started before anything is timed. The
cycles are interleaved one by one, new then old then old then new, so that both see the same
machine; only one side computes at a time (the other waits on its pipe), and each times its
own cycle. Reported per frame set and mode, as :func:`perception.perception_cycle` does for
this code alone (:func:`summary`, :data:`STAGES`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from app.commands.bench.served import ROOT

CHILD = Path(__file__).with_name("perception_child.py")
MODES = ("in_turn", "side_by_side")
STAGES = {
    "detect": ("detect_fix", "detect_eih"),
    "surface": ("surface_fix", "surface_eih"),
    "associate": ("associate",),
    "localise": ("localise",),
}


def write_frames(frames: dict[str, list[dict]], path: Path) -> None:
    """The frame sets as plain dicts and arrays (any revision's frame types rebuild them)."""
    plain = {
        name: [
            {k: dataclasses.asdict(f) if f is not None else None for k, f in s.items()}
            for s in sets
        ]
        for name, sets in frames.items()
    }
    with open(path, "wb") as f:
        pickle.dump(plain, f)


class Side:
    """One child running cycles on request (see :mod:`perception_child`)."""

    def __init__(self, tree: Path, frames: Path) -> None:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        self.proc = subprocess.Popen(
            [sys.executable, "-c", CHILD.read_text(), str(frames)],
            cwd=tree,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        ready = self._reply()
        if ready.get("ready") is not True:
            raise RuntimeError(f"the perception child in {tree} did not start: {ready}")
        self.localisation = Path(ready["localisation"])
        if self.localisation != tree.resolve() / "localisation":
            self.close()
            raise RuntimeError(
                f"the perception child in {tree} imported {self.localisation}, not its own"
            )

    def cycle(self, name: str, index: int, mode: str) -> dict:
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{name} {index} {mode}\n")
        self.proc.stdin.flush()
        return self._reply()

    def _reply(self) -> dict:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the perception child ended (exit {self.proc.wait()})")
        return json.loads(line)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            assert self.proc.stdin is not None
            self.proc.stdin.write("\n")
            self.proc.stdin.close()
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@contextlib.contextmanager
def sides(trees: dict[str, Path], frames: dict[str, list[dict]]) -> Iterator[dict[str, Side]]:
    with tempfile.TemporaryDirectory(prefix="pickpoint-perception-") as tmp:
        path = Path(tmp) / "frames.pkl"
        write_frames(frames, path)
        started: dict[str, Side] = {}
        try:
            for name, tree in trees.items():
                started[name] = Side(tree, path)
            yield started
        finally:
            for side in started.values():
                side.close()


def compare(frames: dict[str, list[dict]], cycles: int, old_tree: Path | None) -> dict:
    """Per frame set: each side's median ms in turn and side by side, and its stages'."""
    trees = {"new": ROOT, **({"old": old_tree} if old_tree is not None else {})}
    out: dict = {"cycles": cycles, "order": "interleaved cycle by cycle: new, old, old, new"}
    with sides(trees, frames) as running:
        for name, sets in frames.items():
            totals = {s: {m: [] for m in MODES} for s in running}
            stages = {s: {m: {k: [] for k in STAGES} for m in MODES} for s in running}
            both: dict[str, list[int]] = {s: [] for s in running}
            for i in range(cycles):
                for mode in MODES:
                    for s in sorted(running, reverse=i % 2 == 0):  # which goes first alternates
                        r = running[s].cycle(name, i % len(sets), mode)
                        totals[s][mode].append(r["ms"])
                        for stage, keys in STAGES.items():
                            stages[s][mode][stage].append(sum(r["timings_ms"][k] for k in keys))
                        both[s].append(r["both"])
            out[name] = {
                "frame_sets": len(sets),
                **{
                    s: {
                        "fruits_seen_by_both_median": statistics.median(both[s]),
                        **{m: summary(totals[s][m], stages[s][m]) for m in MODES},
                    }
                    for s in running
                },
            }
    return out


def summary(totals: list[float], stages: dict[str, list[float]]) -> dict:
    """The median and p90 ms of ``totals``, each stage's median and its share of their sum."""
    median = {k: statistics.median(v) for k, v in stages.items()}
    total = statistics.median(totals)
    return {
        "median_ms": round(total, 2),
        "p90_ms": round(sorted(totals)[int(0.9 * (len(totals) - 1))], 2),
        "stage_median_ms": {k: round(v, 2) for k, v in median.items()},
        # with the cameras side by side, detect and surface overlap: shares of the stage sum
        "stage_share": {k: round(v / sum(median.values()), 3) for k, v in median.items()},
    }
