"""How far franky's joint motions stray from the straight line in joint space that the
whole-robot check certifies (``robot/safety/collision.py``: "the straight joint motion, as the
FR3's joint motions are, in q").

On the simulated rig, the guarded arm moves from home to the observation pose of each of the
first fruits the fixed camera sees and back, as the harvest loop does; every 2 ms the measured
``q`` and franky's commanded ``q_d`` are read. For each sample, its nearest point on the chord
(by projection in q) is compared with it: the largest joint deviation (mrad) and the largest
distance (mm) between where any of the robot's collision geometries is and where it would be
on the chord. The certificate keeps 5 mm between samples on the path it is given; the guard
gives it the path franky will command (``robot.arm.dynamics.commanded_path``), not the chord,
since this measured that they differ by most of the margin.

    MUJOCO_GL=egl python tests/bench/joint_path_deviation.py [--views 4]

Measured 2026-12-18 on the 2-core VM, home ↔ the views of four fruit (1.5–1.7 rad on the
joint that moves most): commanded ``q_d`` 5.7–7.8 mrad and 4.2–7.4 mm off the chord, measured
``q`` 17.7–20.6 mrad and 5.5–9.2 mm. The commanded path is Ruckig's time-synchronised one
(an offline Ruckig trajectory with franky's joint limits and ``Synchronization.Time`` follows
``q_d`` within 3.2 mrad, a phase-synchronised, straight one within 5.2), not the chord.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np
import pinocchio as pin

log = logging.getLogger(__name__)


def origins(robot, data, gdata, q: np.ndarray) -> np.ndarray:
    """Every collision geometry's origin (G, 3), m, at ``q`` (the hand open)."""
    pin.updateGeometryPlacements(robot.model, data, robot.geom, gdata, robot.full_q(q, 0.08))
    return np.array([gdata.oMg[g].translation for g in range(robot.geom.ngeoms)])


def deviation(robot, a: np.ndarray, b: np.ndarray, qs: np.ndarray) -> tuple[float, float]:
    """(largest joint deviation rad, largest geometry displacement m) of ``qs`` from the
    chord ``a → b``."""
    data, gdata = robot.model.createData(), pin.GeometryData(robot.geom)
    d = b - a
    s = np.clip(((qs - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    on_chord = a + s[:, None] * d
    joint = float(np.abs(qs - on_chord).max())
    cart = max(
        float(
            np.linalg.norm(
                origins(robot, data, gdata, q) - origins(robot, data, gdata, c), axis=1
            ).max()
        )
        for q, c in zip(qs, on_chord, strict=True)
    )
    return joint, cart


def main() -> None:
    from app.harvest.layout import CellLayout
    from app.harvest.planning import NoViewpoint, observation_viewpoint
    from localisation.detection.onnx import default_detector
    from localisation.pipeline import perceive
    from robot.cell import Cell
    from robot.safety.robot_geometry import RobotCollision
    from robot.sim.process import sim_rig

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--views", type=int, default=4, help="fruit whose view pose is visited")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    robot = RobotCollision()
    with sim_rig("default", host="127.0.0.92", port=1392) as rig, Cell.simulated(rig) as cell:
        arm = CellLayout.from_scenario(rig.scenario).guard(cell.arm)
        home = cell.arm.state().q
        targets = []
        home_frame = cell.capture(fresh=True)["fix"]
        for fruit in perceive({"fix": home_frame, "eih": None}, default_detector()).fruits:
            s = fruit.fix.surface
            centre = s.p_base + rig.scenario.nominal_radius * s.ray_base
            try:
                vp = observation_viewpoint(
                    cell.kinematics, centre, cell.calibration.T_flange_eih, home
                )
            except NoViewpoint:
                continue
            targets.append(vp.q)
            if len(targets) == args.views:
                break
        print("move                 |Δq| max rad   q: mrad   mm    q_d: mrad   mm")
        for k, target in enumerate(targets):
            for name, goal in ((f"home → view {k}", target), (f"view {k} → home", home)):
                a = cell.arm.state().q
                arm.move_joints(goal, asynchronous=True)
                q, q_d = [], []
                t0 = time.perf_counter()
                while not cell.arm.wait(0.0) and time.perf_counter() - t0 < 10.0:
                    state = cell.arm._robot.state  # (franky's: the commanded q_d too)
                    q.append(np.array(state.q))
                    q_d.append(np.array(state.q_d))
                    time.sleep(0.002)
                cell.arm.finish()
                cell.arm.wait_settled()
                jq, cq = deviation(robot, a, goal, np.array(q))
                jd, cd = deviation(robot, a, goal, np.array(q_d))
                print(
                    f"{name:<20} {np.abs(goal - a).max():>10.2f} {jq * 1e3:>10.1f} "
                    f"{cq * 1e3:>5.1f} {jd * 1e3:>11.1f} {cd * 1e3:>5.1f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
