"""One side of ``pickpoint bench perception --baseline``: perception cycles on frames from a
file, timed here and reported one line of JSON per cycle, on demand.

The parent (:mod:`app.commands.bench.perception_side`) runs this file's text with ``python
-c`` in a checkout (this one, or an older revision's worktree), so the ``localisation`` it
imports is that checkout's, and only the calls every revision measured has are used:
``perceive(frames, detector, localisers, executor=)``, ``default_detector()``, ``GEOMETRIC``
and the frame types. Its protocol, a line each way: the parent sends ``SET INDEX MODE``
(``MODE`` ``in_turn`` or ``side_by_side``), the child answers ``{"ms": …, "timings_ms": {…},
"both": fruits seen by both cameras}``; an empty line ends it. Before the first it prints
``{"ready": true, "localisation": the package's folder}``, its models loaded and each frame
set perceived once.
"""

from __future__ import annotations

import json
import pickle
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import localisation
from localisation.detection.onnx import default_detector
from localisation.localisers import GEOMETRIC
from localisation.pipeline import perceive
from localisation.types import Intrinsics, RGBDFrame


def frames_from(path: str) -> dict[str, list[dict[str, RGBDFrame | None]]]:
    """The frame sets written by ``perception_side.write_frames``, as this tree's frames."""
    with open(path, "rb") as f:
        plain = pickle.load(f)  # the parent's own file, just written

    def frame(d: dict | None) -> RGBDFrame | None:
        if d is None:
            return None
        return RGBDFrame(**{**d, "intrinsics": Intrinsics(**d["intrinsics"])})

    return {n: [{k: frame(v) for k, v in s.items()} for s in sets] for n, sets in plain.items()}


def main(path: str) -> None:
    frames = frames_from(path)
    detector = default_detector()
    localisers = [cls() for cls in GEOMETRIC.values()]
    with ThreadPoolExecutor(1) as executor:
        modes = {"in_turn": None, "side_by_side": executor}
        for sets in frames.values():
            for e in modes.values():
                perceive(sets[0], detector, localisers, executor=e)  # warm up
        ready = {"ready": True, "localisation": str(Path(localisation.__file__).parent)}
        print(json.dumps(ready), flush=True)
        for line in sys.stdin:
            if not line.strip():
                break
            name, index, mode = line.split()
            sets = frames[name]
            frame_set = sets[int(index) % len(sets)]
            t0 = time.perf_counter()
            result = perceive(frame_set, detector, localisers, executor=modes[mode])
            ms = (time.perf_counter() - t0) * 1e3
            both = sum(bool(f.fix and f.eih) for f in result.fruits)
            print(json.dumps({"ms": ms, "timings_ms": result.timings_ms, "both": both}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
