"""``GET /fruits`` (what perception sees now) and ``POST /localise`` (stateless: observations
in, picking points out, with any method).

The ``/localise`` body is parsed and validated off the event loop (:mod:`app.api.bodies`), and
its reply rendered to JSON in the worker thread too: a batch of the body limit must not hold
back ``POST /stop``. One batch computes at a time (the work is Python and holds the
interpreter lock: more threads would not run faster, only make the event loop wait longer)."""

from __future__ import annotations

import threading
import time

import numpy as np
from fastapi import APIRouter, HTTPException
from fastapi.responses import Response

from localisation.observation import Observation

from ..methods import NotTrained, UnknownMethod
from ..perception import estimate_view
from .auth import VIEWER_ERRORS, Viewer
from .bodies import OffLoopBody
from .deps import RuntimeDep, SnapshotDep
from .schemas import NO_CELL, Fruits, LocaliseIn, LocaliseOut, ObservationIn, problem

_one_batch = threading.Lock()

router = APIRouter(
    tags=["localisation"],
    dependencies=[Viewer],
    responses=VIEWER_ERRORS,
    route_class=OffLoopBody,
)


@router.get("/fruits", response_model=Fruits, responses=NO_CELL)
def fruits(runtime: RuntimeDep, snap: SnapshotDep) -> Fruits:
    """The fruits of the newest perception cycle: surface points, scores and G per method."""
    return Fruits(
        seq=snap.seq,
        captured_at=snap.capture_started,
        age_s=round(time.time() - snap.capture_started, 3),
        methods=list(runtime.methods.enabled_names),
        fruits=snap.fruits,
    )


def observation(o: ObservationIn) -> Observation:
    """The localisers' input from a request body (arrays as the pipeline builds them)."""

    def arr(v, shape=None):
        return None if v is None else np.asarray(v, dtype=np.float64).reshape(shape or (-1,))

    return Observation(
        c_fix=arr(o.c_fix),
        c_eih=arr(o.c_eih),
        T_base_fix=arr(o.T_base_fix, (4, 4)),
        T_base_eih=arr(o.T_base_eih, (4, 4)),
        ray_fix=arr(o.ray_fix),
        ray_eih=arr(o.ray_eih),
        cloud_fix=arr(o.cloud_fix, (-1, 3)),
        cloud_eih=arr(o.cloud_eih, (-1, 3)),
        radius=o.radius,
    )


@router.post(
    "/localise",
    response_model=LocaliseOut,
    responses={
        400: problem("unknown method"),
        409: problem("the learned method has not been trained"),
    },
)
def localise(body: LocaliseIn, runtime: RuntimeDep) -> LocaliseOut:
    """G for each observation with ``method``; an unusable observation gets its reason."""
    try:
        localiser = runtime.methods.get(body.method.value)
    except NotTrained as e:
        raise HTTPException(409, str(e)) from e
    except UnknownMethod as e:  # the schema lists the methods; kept for a stale registry
        raise HTTPException(400, str(e)) from e
    with _one_batch:
        results = [estimate_view(localiser.locate(observation(o))) for o in body.observations]
        out = LocaliseOut(method=body.method.value, results=results)
        return Response(out.model_dump_json(), media_type="application/json")
