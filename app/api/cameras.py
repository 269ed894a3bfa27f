"""Camera images: the newest frame perception used, as JPEG (optionally with its detections
drawn), and an MJPEG stream of them."""

from __future__ import annotations

import asyncio
from enum import StrEnum
from typing import Annotated

import cv2
import numpy as np
from fastapi import APIRouter, Query
from fastapi.responses import Response, StreamingResponse
from starlette.concurrency import run_in_threadpool

from localisation.detection import draw_detections

from ..perception import PerceptionSnapshot
from .auth import VIEWER_ERRORS, Viewer
from .deps import RuntimeDep, SnapshotDep
from .schemas import NO_CELL

router = APIRouter(
    prefix="/cameras", tags=["cameras"], dependencies=[Viewer], responses=VIEWER_ERRORS
)

BOUNDARY = "frame"


class CameraName(StrEnum):
    fixed = "fixed"
    eih = "eih"


KEYS = {CameraName.fixed: "fix", CameraName.eih: "eih"}  # URL name → the cell's key

DrawBoxes = Annotated[bool, Query(description="draw the detection boxes")]
Quality = Annotated[int, Query(ge=10, le=100, description="JPEG quality")]


def encode(snap: PerceptionSnapshot, key: str, annotated: bool, quality: int) -> bytes:
    image = snap.frames[key].color
    if annotated:
        image = draw_detections(image, snap.perception.detections.get(key, []))
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


@router.get(
    "/{name}/frame.jpg",
    response_class=Response,
    responses={200: {"content": {"image/jpeg": {}}, "description": "the newest frame"}, **NO_CELL},
)
async def frame(
    name: CameraName, snap: SnapshotDep, annotated: DrawBoxes = False, quality: Quality = 85
) -> Response:
    jpeg = await run_in_threadpool(encode, snap, KEYS[name], annotated, quality)
    headers = {"Cache-Control": "no-store", "X-Frame-Seq": str(snap.seq)}
    return Response(jpeg, media_type="image/jpeg", headers=headers)


@router.get(
    "/{name}/stream.mjpg",
    response_class=StreamingResponse,
    responses={
        200: {"content": {f"multipart/x-mixed-replace; boundary={BOUNDARY}": {}}},
        **NO_CELL,
    },
)
async def stream(
    name: CameraName,
    runtime: RuntimeDep,
    _first: SnapshotDep,
    annotated: DrawBoxes = False,
    quality: Quality = 70,
    frames: Annotated[int | None, Query(ge=1, description="stop after this many")] = None,
) -> StreamingResponse:
    """Each new frame as it is perceived (``multipart/x-mixed-replace``), until the client
    goes or ``frames`` have been sent."""
    key = KEYS[name]

    async def parts():
        last, sent = None, 0
        while frames is None or sent < frames:
            snap = runtime.perception.latest
            if snap is not None and snap.seq != last:
                jpeg = await run_in_threadpool(encode, snap, key, annotated, quality)
                head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                head += f"Content-Length: {len(jpeg)}\r\n\r\n"
                yield head.encode() + jpeg + b"\r\n"
                last, sent = snap.seq, sent + 1
            await asyncio.sleep(0.02)

    return StreamingResponse(
        parts(),
        media_type=f"multipart/x-mixed-replace; boundary={BOUNDARY}",
        headers={"Cache-Control": "no-store"},
    )
