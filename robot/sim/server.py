"""The rig process: franky-sim's FR3 in the orchard, its cameras, and the truth, served.

Two processes, sharing memory:

- **physics** (the main thread of this process): franky-sim's 1 kHz loop — receive libfranka
  commands, step, send the robot state — on absolute deadlines, so the simulated clock keeps
  pace with the wall clock. After each step it breaks stems pulled past their force and, every
  few steps, leaves a snapshot of the joint positions for the cameras.
- **cameras** (robot/sim/render_worker.py, a process of its own so that rendering never takes
  the GIL from the physics loop, fed and read by robot/sim/camera_feed.py): renders both
  cameras from the latest snapshot, applies the D415 noise model and publishes frames (and,
  when asked, the instance labels).
- **channel** threads here serve the rig channel (robot/sim/protocol.py), one per client.

The libfranka server is franky-sim's, so franky connects to ``robot.host`` exactly as to a real
FR3.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from robot.sim.camera_feed import CameraFeed
from robot.sim.contact_log import ContactLog, sense_leaves
from robot.sim.franky_fixes import STABLE_KV, patch_gripper_aborts
from robot.sim.protocol import serve
from robot.sim.render_worker import camera_intrinsics
from robot.sim.scenario import Scenario
from robot.sim.scene import BOARD_STOWED, CAMERAS, ROBOT_PREFIX, SceneIndex, build_scene
from robot.sim.truth import fruit_truth, robot_contacts
from robot.sim.world import generate_world, true_extrinsics

if TYPE_CHECKING:
    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

log = logging.getLogger(__name__)
_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)

TICK = 0.001  # s, libfranka's control period
SNAPSHOT_EVERY = 2  # physics steps between render snapshots
STEM_EVERY = 4  # physics steps between stem-force checks
STEM_FILTER = 0.4  # weight of the newest stem-force sample (≈10 ms time constant)


@dataclass
class Rates:
    physics_steps: int = 0
    overruns: int = 0
    frames: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CAMERAS, 0))
    since: float = field(default_factory=time.monotonic)


class RigServer:
    """The simulated cell; ``run()`` blocks until ``stop()`` (or SIGINT/SIGTERM)."""

    def __init__(self, scenario: Scenario):
        from franky_sim import SimulationServer
        from franky_sim.mujoco_simulator import MujocoSimulator

        self.scenario = scenario
        self.world = generate_world(scenario)
        self.intrinsics = camera_intrinsics(scenario)
        patch_gripper_aborts()
        self.sim = MujocoSimulator()
        self.robot = self.sim.add_robot(
            initial_q=scenario.robot.initial_q, initial_hand_width=0.08, kv=STABLE_KV
        )
        build_scene(self.sim, self.world)
        self.sim.register_post_step_callback(self._after_step)
        self._server_cls = SimulationServer
        self.lock = threading.Lock()  # guards sim.data between physics and channel threads
        self.running = False
        self.rates = Rates()
        self.cameras: CameraFeed | None = None  # started in run()
        self._steps = 0
        self._started = time.monotonic()
        self.events: list[dict] = []

    # ------------------------------------------------------------------ lifecycle

    def run(self, ready: threading.Event | None = None) -> None:
        host = self.scenario.robot.host
        with self.sim:
            try:
                server = self._server_cls(self.sim, hostname_candidates=[host])
                server.init()
            except OSError as e:
                raise RuntimeError(
                    f"cannot serve the robot on {host}:1337 ({e}); is another rig running?"
                ) from e
            self.model, self.data = self.sim.model, self.sim.data
            self.index = SceneIndex.resolve(self.model, self.world)
            sense_leaves(self.model)  # robot–leaf pairs listed, never pushed on
            self.contact_log = ContactLog(self.model, self.index.fruit_geom)
            self._stem_force = np.zeros(len(self.world.fruits))
            self._neq = self.model.neq
            self._break_force = self.scenario.fruit.stem_break_force
            self._arm_qpos = [  # the arm's joints, then the fingers'
                *self.index.arm_qpos.tolist(),
                *(
                    self.model.jnt_qposadr[self.model.joint(f"{ROBOT_PREFIX}{name}").id]
                    for name in ("finger_joint1", "finger_joint2")
                ),
            ]
            self._fruit_qpos0 = {
                a: self.data.qpos[a : a + 7].copy() for a in self.index.fruit_joint_qpos
            }
            self.cameras = CameraFeed(self.scenario, self.intrinsics, self.model.nq, self._count)
            try:
                self.cameras.start(self.data.qpos, float(self.data.time))  # raises, cleaned up
            except BaseException:
                server.cleanup()
                raise
            try:
                channel = serve(self.scenario.robot.host, self.scenario.robot.rig_port, self.handle)
            except BaseException:
                self.cameras.stop()
                server.cleanup()
                raise
            self.running = True
            log.info(
                "rig ready: robot at %s (libfranka), rig channel at %s:%d, %d fruit",
                host,
                host,
                self.scenario.robot.rig_port,
                len(self.world.fruits),
            )
            if ready is not None:
                ready.set()
            try:
                self._physics_loop(server)
            finally:
                self.running = False
                channel.shutdown()
                channel.server_close()
                self.cameras.stop()
                server.cleanup()

    def stop(self) -> None:
        self.running = False

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop())

    def stop_with(self, parent_pid: int, period: float = 0.5) -> None:
        """Stop when process ``parent_pid`` ends (a rig that a command started must not outlive
        it: a killed trial left its rig holding the address, and the next run refused)."""

        def watch() -> None:  # (a daemon thread: it ends with the process)
            while True:
                try:
                    os.kill(parent_pid, 0)
                except ProcessLookupError:
                    log.warning("process %d that started this rig has ended: stopping", parent_pid)
                    self.stop()
                    return
                except PermissionError:  # alive, another user's
                    pass
                time.sleep(period)

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()

    # ------------------------------------------------------------------ physics thread

    def _physics_loop(self, server: SimulationServer) -> None:
        deadline = time.perf_counter()
        while self.running:
            with self.lock:  # franky-sim's run_once, without its sleep(0) per tick
                for rs in server.robot_servers:
                    rs.process_commands()
                self.sim.step()
                for rs in server.robot_servers:
                    rs.send_state()
            self.rates.physics_steps += 1
            deadline += TICK
            delay = deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:  # fell far behind (machine busy): resynchronise, count it
                self.rates.overruns += 1
                deadline = time.perf_counter()

    def _after_step(self, sim: MujocoSimulator) -> None:
        self._steps += 1
        self.contact_log.step(self.data)  # every step: a brief brush must not be missed
        if self._steps % STEM_EVERY == 0:
            self._break_stems()
        if self._steps % SNAPSHOT_EVERY == 0:
            self._take_snapshot()

    def _break_stems(self) -> None:
        d, idx = self.data, self.index
        active = d.eq_active[idx.stem_eq].astype(bool)
        if not active.any():
            return
        efc_type, efc_id, efc_force = d.efc_type, d.efc_id, d.efc_force
        mask = efc_type == _EQUALITY
        per_eq = np.bincount(efc_id[mask], weights=efc_force[mask] ** 2, minlength=self._neq)
        force = np.sqrt(per_eq[idx.stem_eq])
        self._stem_force += STEM_FILTER * (force - self._stem_force)
        for i in np.flatnonzero(active & (self._stem_force > self._break_force)):
            d.eq_active[idx.stem_eq[i]] = 0
            event = {"event": "stem_broken", "fruit": int(i), "force_n": float(self._stem_force[i])}
            event["sim_time"] = float(d.time)
            self.events.append(event)
            log.info("fruit %d detached: stem force %.1f N", i, self._stem_force[i])

    def _take_snapshot(self) -> None:
        self.cameras.snapshot(self.data.qpos, float(self.data.time))

    def _count(self, cam: str) -> None:
        self.rates.frames[cam] += 1

    # ------------------------------------------------------------------ channel

    def status(self) -> dict:
        elapsed = max(time.monotonic() - self.rates.since, 1e-9)
        out = {
            "sim_time": float(self.data.time),
            "uptime_s": time.monotonic() - self._started,
            "physics_hz": self.rates.physics_steps / elapsed,
            "render_hz": {c: n / elapsed for c, n in self.rates.frames.items()},
            "cameras_alive": self.cameras.alive,
            "overruns": self.rates.overruns,
            "stems_attached": int(self.data.eq_active[self.index.stem_eq].sum()),
            "events": self.events[-50:],
        }
        self.rates = Rates()
        return out

    def handle(self, req: dict) -> tuple[dict, dict]:
        cmd = req.get("cmd")
        if cmd == "hello":
            return {
                "scenario": self.scenario.model_dump(mode="json"),
                "cameras": {c: vars(k) for c, k in self.intrinsics.items()},
                "robot_host": self.scenario.robot.host,
                "fruit_count": len(self.world.fruits),
            }, {}
        if cmd == "status":
            return self.status(), {}
        if cmd == "frame":
            f = self.cameras.wait_frame(
                str(req.get("camera")),
                int(req.get("after", 0)),
                float(req.get("timeout", 2.0)),
                bool(req.get("labels", False)),
            )
            blobs = {"color": f.color, "depth": f.depth}
            header = {"seq": f.seq, "stamp": f.stamp, "camera": req["camera"], "q": f.q}
            if req.get("labels"):
                blobs["instances"] = f.instances
                header["labels"] = f.labels
            return header, blobs
        if cmd == "truth":
            with self.lock:
                fruits = fruit_truth(self.data, self.index, self.world)
                sim_time = float(self.data.time)
            rng = np.random.default_rng()
            sigma = self.scenario.mocap_noise_mm * 1e-3
            for f in fruits:
                f["centre"] = (np.array(f["centre"]) + rng.normal(0, sigma, 3)).tolist()
            return {"sim_time": sim_time, "fruits": fruits}, {}
        if cmd == "contacts":
            with self.lock:
                contacts = robot_contacts(self.model, self.data)
            return {"sim_time": float(self.data.time), "contacts": contacts}, {}
        if cmd == "contact_log":
            with self.lock:
                log_ = self.contact_log.read(float(self.data.time), bool(req.get("reset", True)))
            return log_, {}
        if cmd == "true_extrinsics":
            T_fix, T_eih = true_extrinsics(self.scenario)
            return {"T_base_fix": T_fix.tolist(), "T_flange_eih": T_eih.tolist()}, {}
        if cmd == "joints":
            with self.lock:
                q = self.data.qpos[self._arm_qpos].tolist()
                sim_time = float(self.data.time)
            return {"q": q[:7], "gripper_width": q[7] + q[8], "sim_time": sim_time}, {}
        if cmd == "reset_fruit":
            return self.reset_fruit(), {}
        if cmd == "place_board":
            return self.place_board(req.get("T_base_board")), {}
        if cmd == "shutdown":
            self.stop()
            return {}, {}
        raise ValueError(f"unknown command {cmd!r}")

    def reset_fruit(self) -> dict:
        """Every fruit back on its stem where the world put it, at rest (for repeated trials;
        a fruit in the hand is pulled out of it, so open the hand and clear the tree first)."""
        idx = self.index
        with self.lock:
            for a, d in zip(idx.fruit_joint_qpos, idx.fruit_joint_dof, strict=True):
                self.data.qpos[a : a + 7] = self._fruit_qpos0[a]
                self.data.qvel[d : d + 6] = 0
            self.data.eq_active[idx.stem_eq] = 1
            self._stem_force[:] = 0
            self._take_snapshot()
            sim_time = float(self.data.time)
        self.events.append({"event": "fruit_reset", "sim_time": sim_time})
        log.info("all fruit reset onto their stems")
        return {"sim_time": sim_time, "fruit": len(idx.stem_eq)}

    def place_board(self, T_base_board: list | None) -> dict:
        """Put the calibration board where an operator would (``None`` stows it away)."""
        if T_base_board is None:
            T = np.eye(4)
            T[:3, 3] = BOARD_STOWED
        else:
            T = np.asarray(T_base_board, dtype=np.float64)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError("T_base_board must be a finite 4×4 matrix")
            R = T[:3, :3]
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
                raise ValueError("T_base_board's rotation is not a rotation matrix")
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, T[:3, :3].ravel())
        a, v = self.index.board_qpos, self.index.board_dof
        with self.lock:
            self.data.qpos[a : a + 3] = T[:3, 3]
            self.data.qpos[a + 3 : a + 7] = quat
            self.data.qvel[v : v + 6] = 0
            self._take_snapshot()
        log.info("calibration board %s", "stowed" if T_base_board is None else "placed")
        return {"T_base_board": T.tolist(), "sim_time": float(self.data.time)}
