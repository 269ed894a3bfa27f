"""``GET /health`` and ``GET /state``: attribute reads of the runtime and its loops, no I/O and
no locks, so ``async`` (answered on the event loop, without a hop to the thread pool: that hop
was most of a 2 ms ``/health`` on the 2-core VM)."""

from __future__ import annotations

import time

from fastapi import APIRouter

from app import __version__
from app.service.api.auth import VIEWER_ERRORS, Viewer
from app.service.api.deps import RuntimeDep
from app.service.api.schemas import CameraStatus, Health, PerceptionStats, State
from localisation.types import RIG_CAMERA

router = APIRouter(tags=["status"], dependencies=[Viewer], responses=VIEWER_ERRORS)

IDLE_STATS = {
    "running": False,
    "cycle_hz": 0.0,
    "camera_hz": {},
    "timings_ms": {},
    "seq": None,
    "errors": 0,
    "last_error": None,
    "last_error_at": None,
}


@router.get("/health", response_model=Health)
async def health(runtime: RuntimeDep) -> Health:
    """ok, or degraded with the problems (rig process gone, perception stalled, robot errors)."""
    problems = runtime.problems()
    return Health(
        status="degraded" if problems else "ok",
        rig=runtime.settings.rig,
        version=__version__,
        uptime_s=round(time.time() - (runtime.started_at or time.time()), 1),
        session_id=runtime.session_id,
        problems=problems,
        mqtt=runtime.mqtt.health() if runtime.mqtt is not None else None,
    )


@router.get("/state", response_model=State)
async def state(runtime: RuntimeDep) -> State:
    """The robot (joints, TCP pose, gripper), the harvest state, cameras and perception."""
    tel, perception = runtime.telemetry, runtime.perception
    cameras = []
    if runtime.cell is not None:
        for key, cam in runtime.cell.cameras.items():
            at = perception.last_frame_at.get(key) if perception else None
            connected = cam.is_connected
            cameras.append(
                CameraStatus(
                    name=RIG_CAMERA[key],
                    connected=connected,
                    fps=round(perception.camera_rate[key].hz, 2) if perception else 0.0,
                    last_frame_age_s=round(time.time() - at, 3) if at else None,
                    width=cam.intrinsics.width if connected else None,
                    height=cam.intrinsics.height if connected else None,
                )
            )
    return State(
        robot=tel.robot if tel else None,
        robot_error=tel.robot_error if tel else None,
        harvest={"state": runtime.harvest_state()},
        cameras=cameras,
        perception=PerceptionStats(**(perception.stats() if perception else IDLE_STATS)),
        telemetry_hz=round(tel.rate.hz, 2) if tel else 0.0,
    )
