"""The REST and WebSocket API under ``/api/v1``: one router per resource."""

from fastapi import APIRouter

from app.service.api import (
    calibration,
    cameras,
    farm,
    harvests,
    jobs,
    localise,
    models,
    motion,
    recordings,
    scene,
    session,
    status,
    ws,
)

PREFIX = "/api/v1"

api_router = APIRouter(prefix=PREFIX)
for module in (
    status,
    cameras,
    localise,
    harvests,
    jobs,
    farm,
    models,
    calibration,
    recordings,
    scene,
    motion,
    session,
    ws,
):
    api_router.include_router(module.router)
