"""Harvest jobs: ``POST /harvest/jobs`` (operator), ``GET /harvest/jobs[/{id}]``,
``POST /harvest/jobs/{id}/cancel`` and ``POST /harvest/resume`` (operator).

Job ids are the farm's (one sequence in a shared store): ``GET /harvest/jobs/{id}`` finds
another cell's job too, and ``GET /harvest/jobs`` lists every cell's unless ``?cell=``. Only
the cell that runs a job can cancel or resume it (409 elsewhere)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from pydantic import BaseModel

from app.service.api.auth import OPERATOR_ERRORS, VIEWER_ERRORS, Operator, Viewer
from app.service.api.deps import CellDep, RuntimeDep
from app.service.api.farm import NO_CELL_FOUND, UNKNOWN, CellFilter, KnownQuery
from app.service.api.harvests import attempt_out
from app.service.api.schemas import JobOut, JobRequest, problem
from app.service.harvest_jobs import JobManager, JobRefused, StoreUnavailable
from app.service.runtime import Runtime
from app.service.store import JOB_STATUSES, AttemptFilter, NotFound
from app.service.store.farm import job_counts
from app.service.store.models import Job
from localisation.registry import NotTrained, UnknownMethod

router = APIRouter(prefix="/harvest", tags=["jobs"], dependencies=[KnownQuery])
JobStatus = Annotated[str | None, Query(pattern=f"^({'|'.join(JOB_STATUSES)})$")]

NO_JOBS = {
    503: problem("no cell, harvest jobs are disabled on it (no bin position), or the store fails")
}
REFUSED = {409: problem("the arm is busy, the fruit is unknown or the method is not trained")}
NOT_FOUND = {404: problem("no such job")}


def _jobs(runtime: Runtime) -> JobManager:
    if runtime.jobs is None:
        raise HTTPException(503, "harvest jobs are disabled: no cell, or no bin position set")
    return runtime.jobs


def _job_out(runtime: Runtime, job: Job) -> JobOut:
    attempts = runtime.store.list_attempts(AttemptFilter(job_id=job.id))
    current = runtime.jobs is not None and runtime.jobs.current == job.id
    return JobOut(
        id=job.id,
        cell=job.cell,
        status=job.status,
        method=job.method,
        request=job.request,
        created_at=job.created_at,
        started_at=job.started_at,
        finished_at=job.finished_at,
        error=job.error,
        harvest_state=runtime.harvest_state() if current else None,
        attempts=[attempt_out(a) for a in attempts],
    )


@router.post(
    "/jobs",
    name="create",
    response_model=JobOut,
    status_code=202,
    dependencies=[Operator],
    responses={**OPERATOR_ERRORS, **NO_JOBS, **REFUSED, 422: problem("unknown method")},
)
def start_job(body: JobRequest, runtime: RuntimeDep, _cell: CellDep) -> JobOut:
    """Harvest the listed fruit (ids from ``GET /fruits``), or all the fixed camera sees, with
    ``method``; returns at once with the job (poll it, or watch the WebSocket's events)."""
    jobs = _jobs(runtime)
    try:
        job_id = jobs.submit(body.method, body.fruits)
    except UnknownMethod as e:
        raise HTTPException(422, str(e)) from e
    except (JobRefused, NotTrained) as e:
        raise HTTPException(409, str(e)) from e
    except StoreUnavailable as e:
        raise HTTPException(503, str(e)) from e
    return _job_out(runtime, runtime.store.get_job(job_id))


class JobList(BaseModel):
    count: int
    by_status: dict[str, int]  # every job of the cell (or the farm), by status
    jobs: list[JobOut]


@router.get(
    "/jobs",
    name="list",
    response_model=JobList,
    dependencies=[Viewer],
    responses={**VIEWER_ERRORS, **UNKNOWN, **NO_CELL_FOUND},
)
def list_jobs(
    runtime: RuntimeDep,
    cell: CellFilter,
    status: JobStatus = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> JobList:
    """The newest jobs first, with their attempts (every cell's unless ``cell``)."""
    rows = runtime.store.list_jobs(status=status, cell=cell, limit=limit)
    jobs = [_job_out(runtime, j) for j in rows]
    return JobList(count=len(jobs), by_status=job_counts(runtime.store, cell=cell), jobs=jobs)


@router.get(
    "/jobs/{job_id}",
    name="get",
    response_model=JobOut,
    dependencies=[Viewer],
    responses={**VIEWER_ERRORS, **NOT_FOUND},
)
def get_job(job_id: int, runtime: RuntimeDep) -> JobOut:
    try:
        job = runtime.store.get_job(job_id)
    except NotFound as e:
        raise HTTPException(404, str(e)) from e
    return _job_out(runtime, job)


@router.post(
    "/jobs/{job_id}/cancel",
    name="cancel",
    response_model=JobOut,
    status_code=202,
    dependencies=[Operator],
    responses={**OPERATOR_ERRORS, **NO_JOBS, **NOT_FOUND, 409: problem("the job has ended")},
)
def cancel_job(job_id: int, runtime: RuntimeDep) -> JobOut:
    """End the job after the fruit it is on (at once, if it waits stopped); it goes home."""
    jobs = _jobs(runtime)
    try:
        job = runtime.store.get_job(job_id)
    except NotFound as e:
        raise HTTPException(404, str(e)) from e
    if jobs.current != job_id:
        raise HTTPException(409, f"job {job_id} is not running (status {job.status})")
    jobs.cancel()
    return _job_out(runtime, job)


@router.post(
    "/resume",
    response_model=JobOut,
    status_code=202,
    dependencies=[Operator],
    responses={**OPERATOR_ERRORS, **NO_JOBS, 409: problem("no job waits after a stop")},
)
def resume(runtime: RuntimeDep) -> JobOut:
    """After an emergency stop, go on with the job from the fruit it was on."""
    jobs = _jobs(runtime)
    if jobs.current is None or str(runtime.harvest.state) != "stopped":
        raise HTTPException(409, "no harvest job is waiting after a stop")
    runtime.harvest.resume()
    return _job_out(runtime, runtime.store.get_job(jobs.current))
