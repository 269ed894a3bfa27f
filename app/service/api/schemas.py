"""Request and response bodies. Units: metres, radians, seconds; transforms 4×4 lists of rows
(``T_<to>_<from>``, base frame); times ISO 8601 UTC or unix seconds where named ``*_at`` floats."""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.service.training_jobs import NAME_PATTERN
from localisation.evaluation import METHODS
from localisation.learners import LEARNERS
from localisation.observation import DEFAULT_RADIUS

MethodName = StrEnum("MethodName", {m: m for m in METHODS})
LearnerName = StrEnum("LearnerName", {m: m for m in LEARNERS})

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Mat4 = Annotated[
    list[Annotated[list[Finite], Field(min_length=4, max_length=4)]],
    Field(min_length=4, max_length=4),
]
MAX_OBSERVATIONS = 1000
MAX_CLOUD_POINTS = 20_000


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Problem(BaseModel):
    """Why a request was refused."""

    detail: str


def problem(description: str) -> dict:
    """An OpenAPI ``responses`` entry for a refusal with a message."""
    return {"model": Problem, "description": description}


NO_CELL = {503: problem("no cell, or it has not produced a result yet")}


# ---------------------------------------------------------------------------- health, state


class MqttLink(BaseModel):
    """The farm's MQTT link as ``/health`` shows it (app/service/mqtt/link.py)."""

    connected: bool
    broker: str = Field(description="host:port")
    cell: str
    queued: int = Field(description="attempts in the outbox, waiting for the broker's PUBACK")
    oldest_queued_s: float | None = Field(description="how long the oldest has waited, s")
    outbox_max: int
    sent: int = Field(description="attempts acknowledged by the broker since the start")
    resent: int = Field(description="attempts published again for want of a PUBACK")
    network_restarts: int
    refused: int = Field(description="attempts a full outbox refused, ever (kept in the file)")
    last_error: str | None
    commands: Literal["stop"] | None = Field(description="the commands obeyed; null: none")


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    rig: Literal["sim", "real", "none"]
    version: str
    uptime_s: float
    session_id: int | None
    problems: list[str] = Field(description="why the status is degraded (empty when ok)")
    mqtt: MqttLink | None = Field(
        None, description="the farm's MQTT link (docs/mqtt.md); null without PICKPOINT_MQTT_URL"
    )


class Robot(BaseModel):
    q: list[float] = Field(description="joint positions, rad (7)")
    dq: list[float] = Field(description="joint velocities, rad/s (7)")
    tcp_position: list[float] = Field(description="TCP position, m, base frame")
    T_base_tcp: list[list[float]]
    gripper_width: float | None = Field(description="finger distance, m")
    time_s: float = Field(description="controller time, s")


class CameraStatus(BaseModel):
    name: Literal["fixed", "eih"]
    connected: bool
    fps: float
    last_frame_age_s: float | None
    width: int | None
    height: int | None


class PerceptionStats(BaseModel):
    running: bool
    cycle_hz: float
    camera_hz: dict[str, float]
    timings_ms: dict[str, float] = Field(description="median per stage over the last 50 cycles")
    seq: int | None
    errors: int
    last_error: str | None
    last_error_at: float | None


class HarvestState(BaseModel):
    state: str


class State(BaseModel):
    robot: Robot | None
    robot_error: str | None
    harvest: HarvestState
    cameras: list[CameraStatus]
    perception: PerceptionStats
    telemetry_hz: float


# ---------------------------------------------------------------------------- localisation


class G(BaseModel):
    g: list[float] = Field(description="picking point, m, base frame")
    covariance_mm2: list[list[float]] | None = Field(
        None, description="G's 3×3 covariance, mm², base frame (methods that give one)"
    )
    reach_95_mm: float | None = Field(
        None, description="the 95 % region's longest semi-axis: how far off the centre may be"
    )


class Failed(BaseModel):
    error: str


Estimate = G | Failed


class Fruit(BaseModel):
    id: int
    c_fix: list[float] | None = Field(description="surface point from the fixed camera, m")
    c_eih: list[float] | None = Field(description="surface point from the eye-in-hand camera")
    score_fix: float | None
    score_eih: float | None
    box_fix: list[float] | None = Field(description="x0, y0, x1, y1 in pixels")
    box_eih: list[float] | None
    estimates: dict[str, Estimate] = Field(description="per enabled method")


class Fruits(BaseModel):
    seq: int
    captured_at: float = Field(description="unix time the capture started, s")
    age_s: float
    methods: list[str]
    fruits: list[Fruit]


class ObservationIn(Strict):
    c_fix: Vec3 | None = None
    c_eih: Vec3 | None = None
    T_base_fix: Mat4 | None = None
    T_base_eih: Mat4 | None = None
    ray_fix: Vec3 | None = Field(None, description="ray through the box centre (else the axis)")
    ray_eih: Vec3 | None = None
    cloud_fix: list[Vec3] | None = Field(None, max_length=MAX_CLOUD_POINTS)
    cloud_eih: list[Vec3] | None = Field(None, max_length=MAX_CLOUD_POINTS)
    radius: Finite = Field(DEFAULT_RADIUS, description="nominal fruit radius, m")


class LocaliseIn(Strict):
    method: MethodName
    observations: list[ObservationIn] = Field(min_length=1, max_length=MAX_OBSERVATIONS)


class LocaliseOut(BaseModel):
    method: str
    results: list[Estimate] = Field(description="one per observation, in order")


# ---------------------------------------------------------------------------- history, models


class AttemptOut(BaseModel):
    id: int
    cell: str = Field(description="the cell that made it (PICKPOINT_CELL_ID)")
    job_id: int | None
    session_id: int | None
    method: str
    outcome: str
    fruit_id: int | None
    g: list[float] | None = Field(description="picking point used, m, base frame")
    truth: list[float] | None = Field(description="motion-capture centre (sim), m")
    error_mm: float | None
    started_at: dt.datetime
    finished_at: dt.datetime | None
    duration_s: float | None
    detail: dict[str, Any]


class Attempts(BaseModel):
    count: int
    attempts: list[AttemptOut]


class Learner(BaseModel):
    method: str
    trained: bool = Field(description="a usable trained model is in path")
    path: str | None
    saved: str | None
    dataset: str | None
    n_samples: int | None
    med_mm: Finite | None = Field(
        None, description="held-out MED on its data set (seeded 80/20 splits), mm"
    )
    med_mm_sd: Finite | None = Field(None, description="spread of that MED across splits, mm")
    splits: int | None = Field(None, description="how many splits the MED is the mean of")
    paper_med_mm: float | None = Field(None, description="the paper's Table I MED, mm")
    broken: str | None = Field(
        None, description="why the model in path cannot be used (its meta.json is corrupt)"
    )


class TrainingTask(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    method: str
    dataset: str
    seed: int
    status: Literal["queued", "running", "done", "failed"]
    created_at: dt.datetime
    finished_at: dt.datetime | None
    error: str | None
    model_path: str | None
    n_samples: int | None


class Models(BaseModel):
    learners: list[Learner]
    tasks: list[TrainingTask]


class TrainIn(Strict):
    method: LearnerName
    dataset: str = Field(pattern=NAME_PATTERN, description="a folder in the data sets folder")
    seed: int = Field(0, ge=0, le=2**31 - 1)


class CalibrationOut(BaseModel):
    source: str
    T_base_fix: list[list[float]]
    T_flange_eih: list[list[float]]
    calibrated_at: dt.datetime | None = Field(description="the newest file's date (None: nominal)")
    files: list[str] = Field(description="the calibration files in use (none: nominal)")
    residuals: dict[str, Any] = Field(description="method and residuals per calibration kind")
    store_id: int | None


class Recording(BaseModel):
    name: str
    size_bytes: int
    modified: dt.datetime


class Recordings(BaseModel):
    recordings: list[Recording]


class SceneInfo(BaseModel):
    enabled: bool
    port: int | None = Field(description="viser's port on this host (loopback)")
    update_hz: float = Field(description="3D scene redraws per second")
    clients: int
    recording: str | None = Field(description="this session's recording (GET /recordings/NAME)")
    method_colours: dict[str, list[int]] = Field(
        description="RGB (0–255) of each enabled method's G, the same in the 3D scene"
    )


class Stopped(BaseModel):
    stopped: bool


class Homed(BaseModel):
    q_target: list[float] | None = Field(
        description="the home configuration, rad (None: a stopped harvest job was sent home)"
    )
    q: list[float] = Field(description="the joints measured after the motion, rad")
    settled: bool = Field(description="the joints came to rest within 3 s")


class JobRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    method: str = Field(min_length=1, max_length=40, description="a localisation method")
    fruits: list[Annotated[int, Field(ge=0, le=1000)]] | None = Field(
        None, max_length=100, description="fruit ids from GET /fruits; null: all it sees"
    )


class JobOut(BaseModel):
    id: int
    cell: str = Field(description="the cell that runs it (PICKPOINT_CELL_ID)")
    status: str
    method: str
    request: dict[str, Any]
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    error: str | None
    harvest_state: str | None = Field(description="the controller's state while this job runs")
    attempts: list[AttemptOut]
