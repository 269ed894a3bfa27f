"""``GET /metrics``: the cell in Prometheus's text format (prometheus-client), viewer role.

Everything is read when scraped (a collector over the running service, in a registry of the
app's own), so nothing here instruments the loops and every figure is the service's own:

- ``pickpoint_perception_cycle_hz``, ``pickpoint_camera_frame_hz{camera}``,
  ``pickpoint_perception_stage_seconds{stage}`` (median of the last 50 cycles: capture,
  detect, ..., cycle), ``pickpoint_perception_errors_total``;
- ``pickpoint_harvest_attempts_total{method,outcome}`` and ``pickpoint_harvest_jobs{status}``:
  this cell's rows in the store (so they survive restarts and count what was stored);
  ``pickpoint_store_up`` is 0 when the store did not answer, ``pickpoint_store_writes_waiting``
  the writes queued for a retry;
- ``pickpoint_websocket_clients``, ``pickpoint_events_published_total``;
- ``pickpoint_recording_file_bytes`` (the file being written) and
  ``pickpoint_recordings_bytes`` (everything in the recordings folder);
- ``pickpoint_cell_info{version,rig}``.

Every sample has the label ``cell`` (``PICKPOINT_CELL_ID``): a farm's Prometheus scrapes all
cells into one series each.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from sqlalchemy.exc import SQLAlchemyError
from starlette.requests import Request

from app import __version__
from app.service.api.auth import VIEWER_ERRORS, Viewer
from app.service.runtime import Runtime
from app.service.store.farm import counts, job_counts
from app.service.store.writes import first_line

log = logging.getLogger(__name__)

router = APIRouter(tags=["metrics"], dependencies=[Viewer], responses=VIEWER_ERRORS)


class ServiceCollector(Collector):
    """The figures of one running service (see the module docstring)."""

    def __init__(self, runtime: Runtime):
        self.runtime = runtime

    def collect(self) -> Iterator[Metric]:
        rt = self.runtime
        cell = rt.settings.cell_id

        info = _gauge("pickpoint_cell_info", "this cell's version and rig", ("version", "rig"))
        info.add_metric([cell, __version__, rt.settings.rig], 1)
        yield info
        yield from self._perception(cell)
        yield from self._store(cell)
        ws = _gauge("pickpoint_websocket_clients", "WebSocket clients connected now")
        ws.add_metric([cell], rt.events.subscribers)
        yield ws
        published = CounterMetricFamily(
            "pickpoint_events_published", "events published on the bus", labels=("cell",)
        )
        published.add_metric([cell], rt.events.published)
        yield published
        yield from self._recording(cell)

    def _perception(self, cell: str) -> Iterator[Metric]:
        p = self.runtime.perception
        stats = p.stats() if p is not None else None
        hz = _gauge("pickpoint_perception_cycle_hz", "perception cycles per second")
        frames = _gauge("pickpoint_camera_frame_hz", "frames read per second", ("camera",))
        stages = _gauge(
            "pickpoint_perception_stage_seconds",
            "median duration of a perception stage over the last 50 cycles",
            ("stage",),
        )
        errors = CounterMetricFamily(
            "pickpoint_perception_errors", "perception cycles that failed", labels=("cell",)
        )
        if stats is not None:
            hz.add_metric([cell], stats["cycle_hz"])
            for camera, rate in stats["camera_hz"].items():
                frames.add_metric([cell, camera], rate)
            for stage, ms in stats["timings_ms"].items():
                stages.add_metric([cell, stage], ms / 1e3)
            errors.add_metric([cell], stats["errors"])
        yield from (hz, frames, stages, errors)

    def _store(self, cell: str) -> Iterator[Metric]:
        store, up = self.runtime.store, _gauge("pickpoint_store_up", "1: the store answered")
        attempts = CounterMetricFamily(
            "pickpoint_harvest_attempts",
            "this cell's stored attempts by method and outcome",
            labels=("cell", "method", "outcome"),
        )
        jobs = _gauge("pickpoint_harvest_jobs", "this cell's harvest jobs by status", ("status",))
        try:
            rows = counts(store, cell=store.cell) if store is not None else []
            by_status = job_counts(store, cell=store.cell) if store is not None else {}
        except SQLAlchemyError as e:
            log.warning("metrics: the store did not answer: %s", first_line(e))
            up.add_metric([cell], 0)
        else:
            up.add_metric([cell], 1 if store is not None else 0)
            for _, method, outcome, n in rows:
                attempts.add_metric([cell, method, outcome], n)
            for status, n in sorted(by_status.items()):
                jobs.add_metric([cell, status], n)
        waiting = _gauge("pickpoint_store_writes_waiting", "writes kept to be retried")
        manager = self.runtime.jobs
        waiting.add_metric([cell], manager.writes.waiting if manager is not None else 0)
        yield from (up, attempts, jobs, waiting)

    def _recording(self, cell: str) -> Iterator[Metric]:
        file_bytes = _gauge("pickpoint_recording_file_bytes", "the recording being written")
        recording = self.runtime.recording
        if recording is not None:
            file_bytes.add_metric([cell], _size(recording.path))
        total = _gauge("pickpoint_recordings_bytes", "every file in the recordings folder")
        folder = self.runtime.settings.recordings_dir
        total.add_metric([cell], sum(_size(p) for p in folder.glob("*") if p.is_file()))
        yield from (file_bytes, total)


def _gauge(name: str, doc: str, labels: tuple[str, ...] = ()) -> GaugeMetricFamily:
    return GaugeMetricFamily(name, doc, labels=("cell", *labels))


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def registry_of(runtime: Runtime) -> CollectorRegistry:
    """A registry of the app's own (never the process-wide one: tests build many apps)."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(ServiceCollector(runtime))
    return registry


@router.get(
    "/metrics",
    name="scrape",
    response_class=Response,
    responses={200: {"content": {CONTENT_TYPE_LATEST: {}}, "description": "Prometheus text"}},
)
def metrics(request: Request) -> Response:
    """The cell's metrics in Prometheus's text exposition format."""
    registry = getattr(request.app.state, "metrics", None)
    if registry is None:
        registry = request.app.state.metrics = registry_of(request.app.state.runtime)
    return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)
