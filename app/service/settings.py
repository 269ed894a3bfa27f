"""The service's settings: one pydantic-settings class, from ``PICKPOINT_*`` variables and ``.env``.

Lists (tokens, CORS origins, methods) are comma-separated (``PICKPOINT_METHODS=analytical,lr``)
or JSON. Unsafe or impossible combinations are refused when the settings are built, naming the
field: a real rig without its robot address, an unknown localiser, a short token, or a
non-loopback host without an operator token (see :meth:`Settings.check_exposure`).
"""

from __future__ import annotations

import ipaddress
import re
import socket
from pathlib import Path
from typing import Annotated, Literal
from urllib.parse import urlsplit

from pydantic import AliasChoices, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from localisation.detection.onnx import DEFAULT_MODEL
from localisation.evaluation import METHODS
from localisation.localisers import GEOMETRIC

MIN_TOKEN_LENGTH = 16
DEFAULT_METHODS = tuple(GEOMETRIC)  # learned ones need a trained model: add them by name

CommaList = Annotated[list[str], NoDecode]
CELL_ID_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,64}")


def default_cell_id() -> str:
    """This host's name as a cell id (:func:`host_cell_id`)."""
    return host_cell_id(socket.gethostname())


class SettingsError(ValueError):
    """The settings cannot be used as they are; the message names the field."""


class Settings(BaseSettings):
    """Everything ``pickpoint serve`` needs; every field is ``PICKPOINT_<NAME>`` in the env."""

    model_config = SettingsConfigDict(
        env_prefix="PICKPOINT_", env_file=".env", extra="ignore", validate_default=True
    )

    host: str = Field("127.0.0.1", description="address the HTTP server binds to")
    port: int = Field(8000, ge=1, le=65535)
    rig: Literal["sim", "real", "none"] = Field(
        "sim",
        description="sim: start (or join) the simulated rig; real: RealSense cameras and an FR3; "
        "none: no cell (localisation, history and models only)",
    )
    scenario: str = Field("default", description="sim: scenario name or TOML file")
    seed: int | None = Field(None, description="sim: override the scenario's seed")
    rig_host: str | None = Field(None, description="sim: loopback address of the rig")
    rig_port: int | None = Field(None, ge=1, le=65535, description="sim: rig channel port")
    robot_ip: str | None = Field(None, description="real: the FR3's address")
    realsense_fixed_serial: str | None = Field(None, description="real: fixed camera serial")
    realsense_eih_serial: str | None = Field(None, description="real: eye-in-hand camera serial")
    database_url: str = Field(
        "sqlite:///data/pickpoint.db", description="SQLAlchemy URL (SQLite or PostgreSQL)"
    )
    # the farm (README "Farm"): who this cell is, where its dashboard is
    cell_id: str = Field(
        default_factory=default_cell_id,
        validation_alias=AliasChoices("PICKPOINT_CELL_ID", "cell_id"),
        description="this cell's id in the farm's store, metrics and MQTT topics: "
        "[A-Za-z0-9_-]{1,64}; env CELL_ID or PICKPOINT_CELL_ID; default: the host name",
    )
    cell_url: str | None = Field(
        None,
        validation_alias=AliasChoices("PICKPOINT_CELL_URL", "cell_url"),
        description="this cell's dashboard as other machines reach it (the farm page links "
        "to it), http(s)://...; env CELL_URL or PICKPOINT_CELL_URL",
    )
    viewer_tokens: CommaList = Field(default_factory=list, repr=False)
    operator_tokens: CommaList = Field(default_factory=list, repr=False)
    cors_origins: CommaList = Field(default_factory=list, description="empty: no CORS")
    # cross-site protection and load limits (app/service/api/guard.py, limits.py, cameras.py)
    allowed_hosts: CommaList = Field(
        default_factory=list,
        description="Host names answered besides the loopback ones and `host` (other Hosts get "
        "400: DNS rebinding); '*': any",
    )
    max_body_bytes: int = Field(
        1 << 20, ge=1024, le=1 << 30, description="largest request body, bytes (larger: 413)"
    )
    mjpeg_clients: int = Field(
        64, ge=1, le=10_000, description="MJPEG streams served at once (more: 503)"
    )
    recordings_dir: Path = Path("recordings")
    calibration_dir: Path = Path("data/calibration")
    datasets_dir: Path = Field(Path("data"), description="collected data sets, one per folder")
    models_dir: Path = Field(Path("data/models"), description="trained learners")
    log_dir: Path = Field(Path("data/logs"), description="the rig process's log")
    methods: CommaList = Field(default_factory=lambda: list(DEFAULT_METHODS))
    home_q: list[float] | None = Field(
        None,
        min_length=7,
        max_length=7,
        description="POST /home target, rad; default: the scenario's initial_q on the simulated "
        "rig (robot.kinematics.Q_HOME reaches into its tree), Q_HOME on a real one",
    )
    bin_position: list[float] | None = Field(
        None,
        min_length=2,
        max_length=2,
        description="real cell: the bin's centre (x, y), m, base frame (sim: the scenario's)",
    )
    bin_top: float = Field(0.14, gt=0.0, le=1.0, description="real cell: the bin's rim height, m")
    keep_out: list[list[float]] = Field(
        default_factory=list,
        description="real cell: vertical keep-out cylinders [x, y, radius, height] (m), e.g. "
        "the trunk; the simulated rig takes its trunk from the scenario",
    )
    fruit_radius: float | None = Field(
        None,
        gt=0.005,
        le=0.06,
        description="the variety's nominal fruit radius the geometric methods assume, m; "
        "default: the scenario's mean on the simulated rig, 0.035 (the paper's) on a real cell",
    )
    fruit_radius_max: float | None = Field(
        None,
        gt=0.005,
        le=0.08,
        description="the variety's largest fruit's largest semi-axis, m: a grasp that wide "
        "(plus 2 mm) is still one fruit, not a leaf or a second fruit between the fingers; "
        "default: the scenario's on the simulated rig, 1.08 × the nominal radius on a real cell",
    )
    detector_model: Path = DEFAULT_MODEL
    detector_score: float = Field(0.25, ge=0.0, le=1.0)
    stop_priority: bool = Field(
        True,
        description="run the stop path (the event loop, the halt threads) at a raised CPU "
        "priority where the system allows it (CAP_SYS_NICE); see app/service/priority.py",
    )
    perception_max_hz: float = Field(15.0, gt=0.0, le=100.0)
    telemetry_hz: float = Field(25.0, ge=1.0, le=200.0)
    ws_queue: int = Field(64, ge=1, le=10_000, description="messages buffered per WS client")
    scene: bool = Field(True, description="serve the live 3D scene (viser) beside the API")
    scene_host: str = Field(
        "127.0.0.1", description="where viser listens: loopback only (it has no access control)"
    )
    scene_port: int = Field(
        8080, ge=0, le=65535, description="viser's port (taken: the next free one; 0: any)"
    )
    scene_hz: float = Field(15.0, ge=1.0, le=60.0, description="3D scene redraws per second")
    record: bool = Field(True, description="record the session to <recordings_dir>/*.rrd")
    record_hz: float = Field(25.0, ge=1.0, le=200.0, description="robot samples recorded, Hz")
    record_images_hz: float = Field(
        2.0, ge=0.0, le=30.0, description="colour images (JPEG), boxes and fruit clouds, Hz"
    )
    record_depth_hz: float = Field(
        0.1, ge=0.0, le=30.0, description="depth images, Hz (each 0.6 MB per camera)"
    )
    # What recordings may take of the disk (app.views.quota); None: no limit.
    record_max_bytes: int | None = Field(
        2_000_000_000,
        ge=10_000_000,
        description="one recording file at most, bytes: a longer session goes on in a new file",
    )
    recordings_max_bytes: int | None = Field(
        20_000_000_000,
        ge=10_000_000,
        description="all recordings in recordings_dir, bytes: past ones go, oldest first",
    )
    recordings_max_age_days: float | None = Field(
        None, gt=0.0, description="past recordings older than this are deleted"
    )
    recordings_min_free_bytes: int = Field(
        1_000_000_000,
        ge=0,
        description="free space a recording leaves on its disk: below it, recording stops",
    )
    # The farm's MQTT link (app/service/mqtt, docs/mqtt.md): off while mqtt_url is None; its
    # topics name the cell by cell_id (above).
    mqtt_url: str | None = Field(
        None, description="the broker: mqtt://host[:1883] or mqtts://host[:8883] (TLS); None: off"
    )
    mqtt_username: str | None = Field(None, description="the broker's user for this cell")
    mqtt_password: SecretStr | None = Field(None, repr=False)
    mqtt_tls_ca: Path | None = Field(None, description="mqtts: the CA file (default: system's)")
    mqtt_telemetry_hz: float = Field(1.0, gt=0.0, le=2.0, description="telemetry messages, Hz")
    mqtt_keepalive_s: int = Field(15, ge=5, le=600, description="the last will fires after 1.5×")
    mqtt_outbox: Path = Field(
        Path("data/mqtt-outbox.db"), description="attempts not yet acknowledged by the broker"
    )
    mqtt_outbox_max: int = Field(
        100_000, ge=10, le=10_000_000, description="attempts the outbox holds (full: /health)"
    )
    mqtt_commands: bool = Field(
        False,
        description="obey pickpoint/<cell>/commands/stop (as POST /stop); needs the broker's "
        "credentials, and its ACL must limit who may publish there",
    )

    @field_validator(
        "viewer_tokens",
        "operator_tokens",
        "cors_origins",
        "allowed_hosts",
        "methods",
        mode="before",
    )
    @classmethod
    def _split(cls, value: object) -> object:
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                import json

                return json.loads(text)
            return [v.strip() for v in text.split(",") if v.strip()]
        return value

    @field_validator("viewer_tokens", "operator_tokens")
    @classmethod
    def _strong(cls, tokens: list[str]) -> list[str]:
        for t in tokens:
            if len(t) < MIN_TOKEN_LENGTH:
                raise ValueError(
                    f"a token of {len(t)} characters is too short (at least {MIN_TOKEN_LENGTH}; "
                    "e.g. python -c 'import secrets; print(secrets.token_urlsafe(24))')"
                )
        return tokens

    @field_validator("methods")
    @classmethod
    def _known(cls, methods: list[str]) -> list[str]:
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown method(s) {unknown}; methods: {', '.join(METHODS)}")
        return list(dict.fromkeys(methods))

    @field_validator("cell_id")
    @classmethod
    def _cell_slug(cls, cell: str) -> str:
        if not CELL_ID_PATTERN.fullmatch(cell):
            raise ValueError(
                f"cell_id {cell!r} is not a short slug: 1 to 64 of A-Z a-z 0-9 _ - "
                "(it names the cell in MQTT topics and URLs)"
            )
        return cell

    @field_validator("cell_url")
    @classmethod
    def _cell_url(cls, url: str | None) -> str | None:
        if url is not None and not re.fullmatch(r"https?://[^\s/]+(/\S*)?", url):
            raise ValueError(f"cell_url {url!r} is not an http(s):// URL")
        return url.rstrip("/") if url else url

    @field_validator("home_q")
    @classmethod
    def _within_limits(cls, q: list[float] | None) -> list[float] | None:
        if q is not None:
            from robot.safety.limits import LimitError, check_joint_target

            try:
                check_joint_target(q)
            except LimitError as e:
                raise ValueError(f"home_q: {e}") from None
        return q

    @field_validator("scene_host")
    @classmethod
    def _scene_on_loopback(cls, host: str) -> str:
        if not is_loopback(host):
            raise ValueError(
                f"scene_host {host!r} is reachable from other machines, but the 3D scene (viser) "
                "has no access control: keep it on loopback (e.g. behind an authenticating proxy)"
            )
        return host

    @field_validator("rig_host")
    @classmethod
    def _rig_on_loopback(cls, host: str | None) -> str | None:
        if host is not None and not is_loopback(host):
            raise ValueError(
                f"rig_host {host!r} is not a loopback address, but the rig channel has no "
                "access control and obeys shutdown: keep the simulated rig on 127.0.0.x"
            )
        return host

    @field_validator("mqtt_url")
    @classmethod
    def _broker_url(cls, url: str | None) -> str | None:
        if url is not None:
            parts = urlsplit(url)
            if parts.scheme not in ("mqtt", "mqtts") or not parts.hostname:
                raise ValueError(f"mqtt_url {url!r}: mqtt://host[:port] or mqtts://host[:port]")
            parts.port  # noqa: B018 (raises ValueError on a bad port)
            if parts.username or parts.password:
                raise ValueError(
                    "mqtt_url holds credentials: give them as PICKPOINT_MQTT_USERNAME and "
                    "PICKPOINT_MQTT_PASSWORD (the URL is stored with the session's settings)"
                )
        return url

    @model_validator(mode="after")
    def _largest_fruit_is_no_smaller(self) -> Settings:
        if (
            self.fruit_radius_max is not None
            and self.fruit_radius is not None
            and self.fruit_radius_max < self.fruit_radius
        ):
            raise ValueError(
                f"PICKPOINT_FRUIT_RADIUS_MAX ({self.fruit_radius_max} m) is smaller than "
                f"PICKPOINT_FRUIT_RADIUS ({self.fruit_radius} m): it is the largest fruit's"
            )
        return self

    @model_validator(mode="after")
    def _real_needs_hardware(self) -> Settings:
        if self.rig == "real":
            missing = [
                f"PICKPOINT_{name.upper()}"
                for name in ("robot_ip", "realsense_fixed_serial", "realsense_eih_serial")
                if not getattr(self, name)
            ]
            if missing:
                raise ValueError(f"rig 'real' needs {', '.join(missing)}")
        return self

    @model_validator(mode="after")
    def _commands_need_login(self) -> Settings:
        if self.mqtt_commands and not (self.mqtt_url and self.mqtt_username and self.mqtt_password):
            raise ValueError(
                "mqtt_commands needs PICKPOINT_MQTT_URL, PICKPOINT_MQTT_USERNAME and "
                "PICKPOINT_MQTT_PASSWORD: commands come only through a broker that authenticates"
            )
        return self

    @property
    def open_access(self) -> bool:
        """No token configured: every request is allowed (loopback only, see check_exposure)."""
        return not (self.viewer_tokens or self.operator_tokens)

    def check_exposure(self) -> None:
        """Refuse to serve beyond this machine without an operator token."""
        if not is_loopback(self.host) and not self.operator_tokens:
            raise SettingsError(
                f"host {self.host!r} is reachable from other machines: set "
                "PICKPOINT_OPERATOR_TOKENS (and PICKPOINT_VIEWER_TOKENS) before serving on it, "
                "or serve on 127.0.0.1"
            )

    def describe(self) -> dict:
        """The settings a person may see (no tokens)."""
        return self.model_dump(
            mode="json", exclude={"viewer_tokens", "operator_tokens", "mqtt_password"}
        )


def host_cell_id(host: str) -> str:
    """A host name as a cell id: every character outside ``A-Z a-z 0-9 _ -`` (dots too: the id
    names the cell in MQTT topics, URLs and file names) becomes ``-``, at most 64 characters,
    never empty (so that any host starts with the default)."""
    return re.sub(r"[^A-Za-z0-9_-]", "-", host)[:64] or "cell"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
