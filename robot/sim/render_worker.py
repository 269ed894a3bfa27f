"""The rig's camera process: renders both cameras beside the physics, never inside it.

Rendering and the noise model take ~60 ms of CPU per pair of frames; in the physics process
they would take the GIL from franky-sim's 1 kHz loop. So the rig starts this worker as a
process of its own and they share memory:

- ``state`` (written by physics, read here): a seqlock ``[seq, sim_time, qpos…]`` float64 —
  the writer makes ``seq`` odd, writes, makes it even; a reader retries until it copied a
  consistent, even snapshot.
- ``frames`` (written here, read by the rig channel): per camera :data:`SLOTS` slots of
  ``[seq, stamp]`` + colour + depth + instance mask; slot ``seq % SLOTS`` is written, then its
  ``seq``. After writing, the worker sends ``(camera, seq, (stamp, labels, q))`` on its pipe,
  ``q`` the arm's joints in the snapshot the frame was rendered from.

The worker builds its own copy of the scene from the scenario (the world is deterministic in
its seed), so both processes hold the same model.

The worker runs at a lower CPU priority (nice :data:`RENDER_NICE`): on a real cell the
cameras are hardware of their own, and on a small machine the simulated cameras' software
rendering must not take the CPU from the physics loop or from the service's stop.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import time
from multiprocessing import shared_memory
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import TYPE_CHECKING

import numpy as np

from localisation.types import Intrinsics
from robot.sim.scene import CAMERAS

if TYPE_CHECKING:  # imported where they run (scipy, pydantic)
    from robot.cameras.noise import D415Noise, NoiseBank
    from robot.sim.scenario import Scenario

log = logging.getLogger(__name__)

SLOTS = 3
RENDER_NICE = 10  # a lower CPU priority than the physics and the service (see above)


class FrameSlots:
    """Views of the shared frame memory for a set of cameras."""

    def __init__(self, shm: shared_memory.SharedMemory, intrinsics: dict[str, Intrinsics]):
        self.shm = shm
        self.views: dict[str, list[dict[str, np.ndarray]]] = {}
        offset = 0
        for cam, k in intrinsics.items():
            slots = []
            for _ in range(SLOTS):
                slot = {}
                for name, shape, dtype in self.layout(k):
                    n = int(np.prod(shape)) * np.dtype(dtype).itemsize
                    slot[name] = np.ndarray(shape, dtype, buffer=shm.buf, offset=offset)
                    offset += n
                slots.append(slot)
            self.views[cam] = slots

    @staticmethod
    def layout(k: Intrinsics) -> list[tuple[str, tuple[int, ...], str]]:
        h, w = k.height, k.width
        return [
            ("header", (2,), "f8"),
            ("color", (h, w, 3), "u1"),
            ("depth", (h, w), "f4"),
            ("instances", (h, w), "i2"),
        ]

    @classmethod
    def size(cls, intrinsics: dict[str, Intrinsics]) -> int:
        total = 0
        for k in intrinsics.values():
            for _, shape, dtype in cls.layout(k):
                total += int(np.prod(shape)) * np.dtype(dtype).itemsize
        return total * SLOTS

    def read(self, cam: str, seq: int) -> dict[str, np.ndarray] | None:
        """Copy of the frame ``seq`` of ``cam``, or None if it has been overwritten meanwhile."""
        slot = self.views[cam][seq % SLOTS]
        if int(slot["header"][0]) != seq:
            return None
        out = {k: v.copy() for k, v in slot.items() if k != "header"}
        return out if int(slot["header"][0]) == seq else None


class StateBuffer:
    """The seqlock snapshot of the physics state shared with the worker."""

    def __init__(self, shm: shared_memory.SharedMemory, nq: int):
        self.buf = np.ndarray((2 + nq,), np.float64, buffer=shm.buf)

    @staticmethod
    def size(nq: int) -> int:
        return (2 + nq) * 8

    def write(self, qpos: np.ndarray, sim_time: float) -> None:
        self.buf[0] += 1
        self.buf[1] = sim_time
        self.buf[2:] = qpos
        self.buf[0] += 1

    def read(self) -> tuple[np.ndarray, float]:
        while True:
            s1 = self.buf[0]
            if int(s1) % 2 == 0:
                qpos, t = self.buf[2:].copy(), float(self.buf[1])
                if self.buf[0] == s1:
                    return qpos, t
            time.sleep(0)


def worker_main(scenario_json: str, state_name: str, frames_name: str, conn: Connection) -> None:
    """Entry point of the camera process. Until it sends ``ready`` a failure is sent on the
    pipe as ``("failed", None, None, why)`` first, so the rig can say why it cannot start."""
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    os.nice(RENDER_NICE)
    try:
        world, index, intrinsics, state, slots, shms, renderer = _set_up(
            scenario_json, state_name, frames_name
        )
    except BaseException as e:
        with contextlib.suppress(OSError):
            conn.send(("failed", None, None, f"{type(e).__name__}: {e}"))
        raise
    from robot.sim.truth import instance_labels

    scenario = world.scenario
    state_shm, frames_shm = shms
    cfg = scenario.noise
    noise, bank = scenario_noise(scenario)
    labels_wanted = dict.fromkeys(CAMERAS, False)
    period = 1.0 / scenario.cameras.rate_hz
    conn.send(("ready", None, None, None))
    seq = 0
    next_t = time.perf_counter()
    try:
        while True:
            while conn.poll():
                msg = conn.recv()
                if msg[0] == "stop":
                    return
                if msg[0] == "labels":
                    labels_wanted[msg[1]] = bool(msg[2])
            qpos, stamp = state.read()
            renderer.set_state(qpos)
            seq += 1
            for cam in CAMERAS:
                color, depth = renderer.render(cam)
                slot = slots.views[cam][seq % SLOTS]
                labels = None
                if labels_wanted[cam]:
                    geom_ids = renderer.render_geom_ids(cam)
                    centres = np.stack([qpos[a : a + 3] for a in index.fruit_joint_qpos])
                    instances, labels = instance_labels(
                        geom_ids, index, world, centres, intrinsics[cam], renderer.camera_pose(cam)
                    )
                    slot["instances"][:] = instances
                if cfg.enabled:
                    depth, color = noise.apply(depth, color, intrinsics[cam], bank)
                slot["header"][0] = -1  # being written
                slot["color"][:] = color
                slot["depth"][:] = depth
                slot["header"][1] = stamp
                slot["header"][0] = seq
                # the arm's joints the frame was rendered at: its eye-in-hand pose at exposure
                conn.send(("frame", cam, seq, (stamp, labels, qpos[index.arm_qpos].tolist())))
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.perf_counter()
    except (EOFError, BrokenPipeError):
        return  # the rig went away
    finally:
        renderer.close()
        state_shm.close()
        frames_shm.close()


def _set_up(scenario_json: str, state_name: str, frames_name: str):
    """The camera process's world, shared memory and renderer (an OpenGL context)."""
    from robot.sim.render import SceneRenderer
    from robot.sim.scenario import Scenario
    from robot.sim.scene import SceneIndex, build_model
    from robot.sim.world import generate_world

    scenario = Scenario.model_validate_json(scenario_json)
    world = generate_world(scenario)
    model = build_model(world)
    index = SceneIndex.resolve(model, world)
    intrinsics = camera_intrinsics(scenario)
    state_shm = shared_memory.SharedMemory(name=state_name)
    frames_shm = shared_memory.SharedMemory(name=frames_name)
    state = StateBuffer(state_shm, model.nq)
    slots = FrameSlots(frames_shm, intrinsics)
    renderer = SceneRenderer(model, intrinsics)
    return world, index, intrinsics, state, slots, (state_shm, frames_shm), renderer


def scenario_noise(scenario: Scenario) -> tuple[D415Noise, NoiseBank]:
    """The scenario's D415 noise model and the noise bank a rendering loop draws from."""
    from robot.cameras.noise import D415Noise, NoiseBank

    cfg = scenario.noise
    noise = D415Noise(
        subpixel=cfg.subpixel,
        bias_fraction=cfg.bias_fraction,
        silhouette_holes=cfg.holes,
        color_sigma=cfg.colour_sigma,
    )
    return noise, NoiseBank(np.random.default_rng([scenario.seed, 0xD415]))


def camera_intrinsics(scenario: Scenario) -> dict[str, Intrinsics]:
    """The simulated cameras' intrinsics: square pixels, principal point at the image centre
    (as MuJoCo renders them)."""
    out = {}
    for name in CAMERAS:
        c = getattr(scenario.cameras, name)
        out[name] = Intrinsics(c.width, c.height, c.fy, c.fy, (c.width - 1) / 2, (c.height - 1) / 2)
    return out


def start_worker(
    scenario: Scenario, nq: int
) -> tuple[BaseProcess, Connection, shared_memory.SharedMemory, shared_memory.SharedMemory]:
    """Create the shared memory and start the camera process; returns (process, pipe, state
    memory, frame memory). The caller unlinks the memory when done."""
    from robot.sim.gl import choose_gl_backend

    choose_gl_backend()  # the process inherits it: EGL where there is no display
    intrinsics = camera_intrinsics(scenario)
    state_shm = shared_memory.SharedMemory(create=True, size=StateBuffer.size(nq))
    frames_shm = shared_memory.SharedMemory(create=True, size=FrameSlots.size(intrinsics))
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(
        target=worker_main,
        args=(scenario.model_dump_json(), state_shm.name, frames_shm.name, child),
        name="pickpoint-cameras",
        daemon=True,
    )
    proc.start()
    child.close()
    return proc, parent, state_shm, frames_shm
