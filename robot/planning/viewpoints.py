"""Where to put the arm so that the eye-in-hand camera sees a fruit: observation poses.

Given a rough fruit position (from the fixed camera), candidate camera poses look at it from
``distance`` in front of the tree (from −x) at a set of elevations, azimuths and rolls about
the optical axis; each is turned into a TCP pose through the *calibrated* hand-eye transform,
checked against the workspace and solved with IK. The solution nearest the current
configuration wins. Nothing here moves the arm.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from localisation import geometry as g
from robot.kinematics import FR3Kinematics
from robot.safety import limits

VIEW_DISTANCE = 0.40  # m, camera to fruit centre for a second look (see below)
# A camera 0.30 m from a fruit's centre has its front 0.265 m away: nearer than the D415's
# minimum range (0.28 m at 640×480, robot.cameras.noise), so no depth and no surface point: why
# the harvest loop's side views at 0.30 m never saw a fruit.


@dataclass(frozen=True)
class Viewpoint:
    """An observation pose: joint target, TCP pose and the camera pose it should give."""

    q: np.ndarray
    T_base_tcp: np.ndarray
    T_base_cam: np.ndarray
    elevation_deg: float
    azimuth_deg: float
    roll_deg: float
    approach: tuple[float, float] | None = None  # (yaw°, pitch°) of the grasp axis it is on


class NoViewpoint(RuntimeError):
    """No candidate observation pose is reachable within the limits."""


def camera_pose_looking_at(
    target: np.ndarray, distance: float, elevation_deg: float, azimuth_deg: float, roll_deg: float
) -> np.ndarray:
    """``T_base_cam`` of a camera ``distance`` from ``target``, on the −x side, looking at it
    ``elevation_deg`` downwards, turned ``azimuth_deg`` about z, rolled about its axis."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    view = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
    eye = np.asarray(target, dtype=np.float64) - distance * view
    T = g.look_at(eye, target)
    return T @ g.make_transform(g.rot_z(np.radians(roll_deg)))


def plan_viewpoint(
    kin: FR3Kinematics,
    target: np.ndarray,
    T_flange_cam: np.ndarray,
    q_now: np.ndarray,
    *,
    distance: float = 0.35,
    elevations: Iterable[float] = (40.0, 30.0, 50.0, 20.0, 60.0),
    azimuths: Iterable[float] = (0.0, -20.0, 20.0, -40.0, 40.0),
    rolls: Iterable[float] = (0.0, 90.0, -90.0, 180.0),
    workspace: limits.Workspace | None = None,
    obstacles: Iterable[tuple[np.ndarray, float]] = (),
) -> Viewpoint:
    """The reachable observation pose closest (in joint space) to ``q_now``.

    Args:
        target: rough fruit centre, metres, base frame.
        T_flange_cam: the calibrated hand-eye transform.
        obstacles: ``(point, radius)`` spheres the camera must stay outside (e.g. the trunk).
    Raises:
        NoViewpoint: when no candidate passes the workspace check and IK.
    """
    workspace = workspace or limits.Workspace()
    T_cam_flange = g.invert(np.asarray(T_flange_cam, dtype=np.float64))
    rows, tried = [], 0  # per elevation and azimuth, the poses in the workspace
    azimuths, rolls = list(azimuths), list(rolls)
    for el in elevations:
        for az in azimuths:
            row = []
            for roll in rolls:
                tried += 1
                T_cam = camera_pose_looking_at(target, distance, el, az, roll)
                eye = T_cam[:3, 3]
                if any(np.linalg.norm(eye - np.asarray(p)) < r for p, r in obstacles):
                    continue
                T_tcp = T_cam @ T_cam_flange @ kin.T_flange_tcp
                try:
                    workspace.check(T_tcp, kin.T_flange_tcp)
                except limits.LimitError:
                    continue
                row.append((T_tcp, T_cam, el, az, roll))
            rows.append(row)
    # IK from q_now alone first: a pose it reaches is near q_now, and most that it does not
    # reach are out of reach (a failed solve with restarts costs ten times a successful one);
    # the random restarts only when no pose is reached so
    for restarts in (0, 2):
        best: tuple[float, Viewpoint] | None = None
        for row in rows:
            for T_tcp, T_cam, el, az, roll in row:
                ik = kin.ik(T_tcp, q_now, max_restarts=restarts)
                if not ik.success:
                    continue
                cost = float(np.abs(ik.q - q_now).max())
                if best is None or cost < best[0]:
                    best = (cost, Viewpoint(ik.q, T_tcp, T_cam, el, az, roll))
            if best is not None and best[0] < 1.0:
                return best[1]  # good enough; avoid solving every candidate
        if best is not None:
            return best[1]
    raise NoViewpoint(
        f"no observation pose reaches fruit at {np.round(target, 3).tolist()} m "
        f"({tried} candidates at {distance:.2f} m)"
    )


def line_of_sight_viewpoint(
    kin: FR3Kinematics,
    target: np.ndarray,
    T_flange_cam: np.ndarray,
    eye: np.ndarray,
    q_now: np.ndarray,
    *,
    distances: Iterable[float] = (VIEW_DISTANCE, VIEW_DISTANCE + 0.08),
    spread_deg: float = 10.0,
    workspace: limits.Workspace | None = None,
) -> Viewpoint:
    """The observation pose on the line from another camera's ``eye`` (e.g. the calibrated
    fixed camera's centre) to ``target``, at the first of ``distances`` from the target that
    the arm reaches. Whatever hides the fruit from a camera on that line, nearer the fruit,
    would hide it from ``eye`` too: a fruit the other camera sees, this view sees. Where the
    line itself is out of reach, views up to ``spread_deg`` off it (in elevation or azimuth)
    are taken instead.

    Raises:
        NoViewpoint: as :func:`plan_viewpoint`, when no distance has a reachable view.
    """
    v = np.asarray(target, float) - np.asarray(eye, float)
    v /= np.linalg.norm(v)
    el = float(np.degrees(np.arcsin(-v[2])))
    az = float(np.degrees(np.arctan2(v[1], v[0])))
    off = (0.0, -spread_deg, spread_deg)
    errors = []
    for d in distances:
        try:
            return plan_viewpoint(
                kin,
                target,
                T_flange_cam,
                q_now,
                distance=d,
                elevations=[el + o for o in off],
                azimuths=[az + o for o in off],
                workspace=workspace,
            )
        except NoViewpoint as e:
            errors.append(str(e))
    raise NoViewpoint("; ".join(errors))


OBSERVE_STANDOFF = 0.30  # m from the fruit to the TCP on the approach axis


MAX_VIEW_JOINT_MOVE = 2.0  # rad on any joint: a farther IK branch swings the arm through the cell


def approach_viewpoint(
    kin: FR3Kinematics,
    target: np.ndarray,
    T_flange_cam: np.ndarray,
    q_now: np.ndarray,
    *,
    standoff: float = OBSERVE_STANDOFF,
    workspace: limits.Workspace | None = None,
    approaches: Sequence[tuple[float, float]] = ((0.0, 0.0),),
    max_joint_move: float = MAX_VIEW_JOINT_MOVE,
) -> Viewpoint:
    """The observation pose on a grasp's approach axis: the hand already pointing at the
    fruit ``standoff`` away, so the straight approach can start from where it looked (one motion
    fewer per fruit). The arm camera, aimed 0.35 m beyond the TCP, sees the fruit near the image
    centre, slightly from the side. ``approaches`` are the ``(yaw°, pitch°)`` of
    :func:`robot.planning.grasp.plan_grasp` to try in order (a near fruit's straight one puts the
    hand too close to the base); the view records the one it is on. IK starts from ``q_now``, and
    from random configurations only when no approach is reached so; a solution more than
    ``max_joint_move`` from ``q_now`` on any joint is not taken (seen: a turned view 5.3 rad
    away, on the far side of joint 1).

    Raises:
        NoViewpoint: when every pose is outside the workspace, out of reach or too far off.
    """
    from robot.planning.grasp import plan_grasp

    workspace = workspace or limits.Workspace()
    poses, why = [], []
    for yaw, pitch in approaches:
        try:
            T_tcp = plan_grasp(
                np.asarray(target, float), standoff=standoff, yaw_deg=yaw, pitch_deg=pitch
            ).T_pregrasp
            workspace.check(T_tcp, kin.T_flange_tcp)
        except (ValueError, limits.LimitError) as e:
            why.append(str(e))
            continue
        poses.append((yaw, pitch, T_tcp))
    for restarts in (0, 3):
        for yaw, pitch, T_tcp in poses:
            ik = kin.ik(T_tcp, q_now, max_restarts=restarts)
            if not ik.success:
                why.append(ik.message)
                continue
            move = float(np.abs(ik.q - np.asarray(q_now, float)).max())
            if move > max_joint_move:
                why.append(f"the IK solution is {move:.1f} rad away on a joint")
                continue
            T_cam = T_tcp @ g.invert(kin.T_flange_tcp) @ np.asarray(T_flange_cam, float)
            return Viewpoint(ik.q, T_tcp, T_cam, pitch, yaw, 0.0, approach=(yaw, pitch))
    raise NoViewpoint(
        f"no approach-axis view of {np.round(target, 3).tolist()} m: {why[0] if why else ''}"
    )
