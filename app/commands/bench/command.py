"""``pickpoint bench NAME``: the command, and the benchmarks small enough to live beside it
(IK, cameras, rig stress, learners); perception, the detector, the service and the stop have
modules of their own in this package."""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.commands.bench.detector import bench_detector
from app.commands.bench.machine import machine
from app.commands.bench.perception import bench_perception
from app.commands.bench.planning import add_arguments as add_planning_arguments
from app.commands.bench.planning import bench_planning
from app.commands.bench.service import add_arguments as add_service_arguments
from app.commands.bench.service import bench_service
from app.commands.bench.stop import add_arguments as add_stop_arguments
from app.commands.bench.stop import bench_stop

if TYPE_CHECKING:  # pinocchio is imported where the benchmark runs
    from robot.kinematics import FR3Kinematics

Benchmark = Callable[[argparse.Namespace], dict]

log = logging.getLogger(__name__)

BENCHMARKS: dict[str, Benchmark] = {
    "detector": bench_detector,
    "perception": bench_perception,
    "planning": bench_planning,
    "service": bench_service,
    "stop": bench_stop,
}


def benchmark(name: str) -> Callable[[Benchmark], Benchmark]:
    def deco(fn: Benchmark) -> Benchmark:
        BENCHMARKS[name] = fn
        return fn

    return deco


@benchmark("ik")
def bench_ik(args: argparse.Namespace) -> dict:
    """IK on poses from FK of random in-limit configurations, seeded from home."""
    from robot.kinematics import FR3Kinematics
    from robot.safety import limits

    kin = FR3Kinematics()
    rng = np.random.default_rng(args.seed)
    times, successes, restarts = [], 0, []
    for _ in range(args.n):
        T = kin.fk(rng.uniform(limits.Q_MIN, limits.Q_MAX))
        t0 = time.perf_counter()
        result = kin.ik(T)
        times.append(time.perf_counter() - t0)
        successes += result.success
        restarts.append(result.restarts)
    return {
        "benchmark": "ik",
        "machine": machine(),
        "poses": args.n,
        "success_rate": successes / args.n,
        "median_ms": statistics.median(times) * 1e3,
        "p90_ms": float(np.percentile(times, 90) * 1e3),
        "median_fk_us": _median_fk_us(kin, rng),
        "mean_restarts": float(np.mean(restarts)),
    }


@benchmark("cameras")
def bench_cameras(args: argparse.Namespace) -> dict:
    """Both simulated cameras read at full rate by a client, as the service reads them."""
    import threading

    from robot.cameras import FixedMount
    from robot.cameras.sim import SimCamera
    from robot.sim.process import sim_rig

    with sim_rig(args.scenario) as rig:
        counts = {"fixed": 0, "eih": 0}
        latency: dict[str, list[float]] = {"fixed": [], "eih": []}
        stop = threading.Event()

        def reader(name: str) -> None:
            with SimCamera(
                name,
                mount=FixedMount(np.eye(4)),
                channel=None,
                port=rig.channel.port,
                host=rig.channel.host,
            ) as cam:
                while not stop.is_set():
                    t0 = time.perf_counter()
                    cam.read(timeout=5)
                    latency[name].append(time.perf_counter() - t0)
                    counts[name] += 1

        threads = [threading.Thread(target=reader, args=(c,), daemon=True) for c in counts]
        for t in threads:
            t.start()
        time.sleep(3.0)  # warm up
        rig.channel.status()  # resets the rig's counters
        start = {c: counts[c] for c in counts}
        t0 = time.perf_counter()
        time.sleep(args.seconds)
        elapsed = time.perf_counter() - t0
        status = rig.channel.status()
        got = {c: (counts[c] - start[c]) / elapsed for c in counts}
        stop.set()
        for t in threads:
            t.join(timeout=10)
    return {
        "benchmark": "cameras",
        "machine": machine(),
        "seconds": round(elapsed, 1),
        "client_fps": got,
        "both_cameras_fps": min(got.values()),
        "rig_render_hz": status["render_hz"],
        "rig_physics_hz": status["physics_hz"],
        "rig_overruns": status["overruns"],
        "read_ms_median": {c: statistics.median(v) * 1e3 for c, v in latency.items() if v},
    }


@benchmark("rig-stress")
def bench_rig_stress(args: argparse.Namespace) -> dict:
    """``-n`` consecutive arm motions through franky while both cameras are read at full rate;
    counts the motions that failed (communication errors, reflexes)."""
    import threading

    from robot.arm.base import ArmError
    from robot.arm.franky import FrankyArm
    from robot.cameras import FixedMount
    from robot.cameras.sim import SimCamera
    from robot.kinematics import Q_HOME
    from robot.sim.process import sim_rig

    rng = np.random.default_rng(args.seed)
    with (
        sim_rig(args.scenario, host=args.host, port=args.port) as rig,
        FrankyArm(rig.robot_host) as arm,
    ):
        stop = threading.Event()
        frames = {"fixed": 0, "eih": 0}

        def reader(name: str) -> None:
            cam = SimCamera(
                name, mount=FixedMount(np.eye(4)), host=rig.channel.host, port=rig.channel.port
            )
            with cam:
                while not stop.is_set():
                    cam.read(timeout=5)
                    frames[name] += 1

        threads = [threading.Thread(target=reader, args=(c,), daemon=True) for c in frames]
        for t in threads:
            t.start()
        errors: list[str] = []
        durations = []
        t_start = time.perf_counter()
        kin = arm.kinematics
        for i in range(args.n):
            while True:  # varied targets around home that keep every link out of the tree
                q = Q_HOME + rng.uniform(-0.35, 0.35, 7)
                links = [T[:3, 3] for T in kin.link_poses(q).values()]
                tcp = kin.fk(q)[:3, 3]
                if max(p[0] for p in [*links, tcp]) < 0.36 and tcp[2] > 0.25:
                    break
            t0 = time.perf_counter()
            try:
                arm.move_joints(q)
            except ArmError as e:
                errors.append(f"motion {i}: {e}")
                arm.recover()
            durations.append(time.perf_counter() - t0)
            if (i + 1) % 20 == 0:
                log.info("%d/%d motions, %d errors", i + 1, args.n, len(errors))
        elapsed = time.perf_counter() - t_start
        stop.set()
        status = rig.channel.status()
        contacts = rig.channel.request("contacts")[0]["contacts"]
    return {
        "benchmark": "rig-stress",
        "robot_world_contacts_at_end": len(contacts),
        "machine": machine(),
        "motions": args.n,
        "failed_motions": len(errors),
        "errors": errors[:10],
        "motion_s_median": statistics.median(durations),
        "camera_fps_during": {c: n / elapsed for c, n in frames.items()},
        "rig_physics_hz": status["physics_hz"],
    }


@benchmark("learners")
def bench_learners(args: argparse.Namespace) -> dict:
    """One-sample prediction: onnxruntime (how the service predicts) against scikit-learn, and
    how far apart their predictions are on inputs spread over the training range."""
    import tempfile

    import onnxruntime

    from localisation.learners import LEARNERS, LearnedLocaliser
    from localisation.observation import Observation
    from localisation.onnx.serving import OnnxLearner, save_learner

    rng = np.random.default_rng(args.seed)
    T = np.eye(4)
    T[2, 3] = -1.0  # a camera below the points, looking up: every point is in front of it

    def obs(g: np.ndarray) -> Observation:
        return Observation(g + rng.normal(0, 0.01, 3), g + rng.normal(0, 0.01, 3), T, T)

    g = rng.uniform([0.4, -0.2, 0.3], [0.7, 0.2, 0.7], size=(60, 3))
    train = [obs(x) for x in g]
    sample = [obs(np.array([0.55, 0.0, 0.5]))]
    spread = [obs(x) for x in rng.uniform([0.4, -0.2, 0.3], [0.7, 0.2, 0.7], size=(200, 3))]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in LEARNERS:
            learner = LearnedLocaliser(name, seed=args.seed).fit(train, g)
            onnx = OnnxLearner(save_learner(learner, Path(tmp)))
            expected = learner.predict(spread)
            one_by_one = np.array([onnx.predict([o])[0] for o in spread])
            deviation = max(
                np.abs(onnx.predict(spread) - expected).max(), np.abs(one_by_one - expected).max()
            )
            out[name] = {
                "onnx_us": _median_us(lambda o=onnx: o.predict(sample), args.n),
                "sklearn_us": _median_us(
                    lambda m=learner: m.predict(sample), max(args.n // 10, 20)
                ),
                "max_deviation_mm": float(f"{deviation * 1e3:.2g}"),
            }
            out[name]["speedup"] = round(out[name]["sklearn_us"] / out[name]["onnx_us"], 1)
            log.info("%s: %s", name, out[name])
    return {
        "benchmark": "learners",
        "machine": machine(),
        "onnxruntime": f"{onnxruntime.__version__}, 1 thread",
        "repeats": args.n,
        "target_onnx_us": 50,
        "missed": [name for name, r in out.items() if r["onnx_us"] > 50],
        "methods": out,
    }


def _median_us(fn: Callable[[], object], n: int) -> float:
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times) * 1e6, 1)


def _median_fk_us(kin: FR3Kinematics, rng: np.random.Generator) -> float:
    from robot.safety import limits

    qs = rng.uniform(limits.Q_MIN, limits.Q_MAX, size=(2000, 7))
    times = []
    for q in qs:
        t0 = time.perf_counter()
        kin.fk(q)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print its figures as JSON")
    p.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark")
    p.add_argument("-n", type=int, default=1000, help="number of samples (default 1000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seconds", type=float, default=20.0, help="duration of timed benchmarks")
    p.add_argument("--scenario", metavar="FILE", help="scenario for benchmarks that need the rig")
    p.add_argument("--data", metavar="DIR", help="data set for benchmarks that read one")
    p.add_argument("--host", help="rig address for benchmarks that start one")
    p.add_argument("--port", type=int, help="rig channel port for benchmarks that start one")
    p.add_argument("--model", metavar="PATH", help="ONNX detector (default: the shipped one)")
    p.add_argument("--json", metavar="OUT", help="also write the figures to this file")
    add_stop_arguments(p)
    add_planning_arguments(p)
    add_service_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    result = BENCHMARKS[args.name](args)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0
