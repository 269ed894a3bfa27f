"""Scenario files: the TOML description of a simulated cell, validated at load.

A scenario states everything the rig builds — tree, fruit, cameras, bin, lighting, sensor noise
and the calibration error the cell starts with — and a seed; the same file and seed give the
same world. Unknown keys, impossible values and fruit the arm cannot reach are refused with a
message naming the field (:class:`ScenarioError`).

The shipped scenarios are in ``robot/scenarios/``; ``load_scenario("default")`` finds them by
name, any other argument is a path.
"""

from __future__ import annotations

import ipaddress
import tomllib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from robot.safety import limits
from robot.sim.reach import check_region_reachable

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"

Vec3 = tuple[float, float, float]
Colour = tuple[
    Annotated[float, Field(ge=0, le=1)],
    Annotated[float, Field(ge=0, le=1)],
    Annotated[float, Field(ge=0, le=1)],
]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or describes an impossible cell."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RobotConfig(_Strict):
    """Where franky-sim serves the FR3 and where the rig's own channel listens (a loopback
    address: neither has access control, and the channel obeys ``shutdown``), and the joints
    the arm starts at (within the FR3's limits)."""

    host: str = "127.0.0.1"
    rig_port: Annotated[int, Field(ge=1024, le=65535)] = 1340
    initial_q: tuple[float, float, float, float, float, float, float] = (
        0.0,
        -0.5,
        0.0,
        -2.2,
        0.0,
        1.7,
        0.785,
    )

    @field_validator("host")
    @classmethod
    def _loopback(cls, host: str) -> str:
        if not is_loopback(host):
            raise ValueError(
                f"{host!r} is not a loopback address: the rig serves the robot and its channel "
                "(which has no access control and obeys shutdown) on it; use 127.0.0.x"
            )
        return host

    @field_validator("initial_q")
    @classmethod
    def _within_limits(cls, q: tuple[float, ...]) -> tuple[float, ...]:
        limits.check_joint_target(q)  # a LimitError (ValueError) names the joint and limit
        return q


def is_loopback(host: str) -> bool:
    """Whether ``host`` is ``localhost`` or a loopback IP address (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class TreeConfig(_Strict):
    """An artificial tree in front of the robot: a trunk, a branch to each fruit, leaves."""

    trunk_position: tuple[float, float] = (0.85, 0.0)
    trunk_height: Positive = 1.1
    trunk_radius: Positive = 0.045
    branch_radius: Positive = 0.008
    # When set, fruit are drawn again until every stem's branch keeps this far (m) from the
    # other fruit's surfaces (None: a branch may pass through another fruit, as it always could).
    branch_clearance: NonNegative | None = None
    extra_branches: Annotated[int, Field(ge=0, le=50)] = 6
    # Of the extra branches, how many grow towards the robot, through the fruit's side of the
    # canopy (kept clear of every fruit); the others grow away from the robot.
    front_branches: Annotated[int, Field(ge=0, le=50)] = 0
    leaves: Annotated[int, Field(ge=0, le=2000)] = 120
    leaf_size: tuple[Positive, Positive] = (0.045, 0.022)
    # Leaves placed between fruit and the cameras; 0 = none, 1 = about one per fruit.
    occluding_leaves_per_fruit: NonNegative = 0.5
    # Places tried per occluding leaf, each clear of the other fruit; one that fits none is left
    # out (more tries make the count per fruit exact in a crowded tree).
    occluder_tries: Annotated[int, Field(ge=1, le=100)] = 1
    canopy_min: Vec3 = (0.45, -0.40, 0.25)
    canopy_max: Vec3 = (0.90, 0.40, 1.05)
    leaf_colour: Colour = (0.16, 0.42, 0.12)
    bark_colour: Colour = (0.36, 0.25, 0.16)

    @model_validator(mode="after")
    def _front_among_extra(self) -> TreeConfig:
        if self.front_branches > self.extra_branches:
            raise ValueError(
                f"front_branches {self.front_branches} is more than extra_branches "
                f"{self.extra_branches} (the front ones are among the extra ones)"
            )
        return self


class FruitConfig(_Strict):
    """Fruit hanging on stems; centres are sampled uniformly in the region."""

    count: Annotated[int, Field(ge=1, le=40)] = 6
    region_min: Vec3 = (0.48, -0.25, 0.35)
    region_max: Vec3 = (0.62, 0.25, 0.70)
    radius_mean: Positive = 0.035
    radius_sd: NonNegative = 0.0
    radius_min: Positive = 0.02
    radius_max: Positive = 0.06
    shape: Literal["sphere", "ellipsoid"] = "sphere"
    # Ellipsoid semi-axes are radius · (1 + U(−spread, spread)) per axis.
    axis_spread: Annotated[float, Field(ge=0, lt=0.5)] = 0.0
    density: Positive = 850.0  # kg/m³ (an orange is about 0.85 g/cm³)
    stem_length: Positive = 0.015
    stem_break_force: Positive = 12.0  # N, a pull beyond this detaches the fruit
    min_gap: NonNegative = 0.03  # m between fruit surfaces
    # Fruit hung in pairs: this many fruit are placed beside an earlier one with exactly
    # ``neighbour_gap`` m between their surfaces (a cluster, as on a real tree).
    neighbours: Annotated[int, Field(ge=0, le=20)] = 0
    neighbour_gap: NonNegative = 0.015
    colour: Colour = (0.95, 0.45, 0.05)
    colour_jitter: Annotated[float, Field(ge=0, le=0.3)] = 0.05

    @model_validator(mode="after")
    def _radius_range(self) -> FruitConfig:
        if self.radius_min > self.radius_mean or self.radius_mean > self.radius_max:
            raise ValueError(
                f"radius_mean {self.radius_mean} m must lie in [radius_min {self.radius_min}, "
                f"radius_max {self.radius_max}]"
            )
        for i, name in enumerate("xyz"):
            if self.region_min[i] > self.region_max[i]:
                raise ValueError(f"region_min.{name} is above region_max.{name}")
        if self.neighbours and self.neighbours > self.count // 2:
            raise ValueError(
                f"neighbours {self.neighbours} is more than half of count {self.count} (each "
                "neighbour hangs beside a fruit placed on its own)"
            )
        if self.neighbours and self.neighbour_gap < self.min_gap:
            raise ValueError(
                f"neighbour_gap {self.neighbour_gap} m is below min_gap {self.min_gap} m "
                "(no two fruit surfaces may be closer than min_gap)"
            )
        return self


class CameraIntrinsicsConfig(_Strict):
    """Pinhole intrinsics of the colour stream (depth is aligned to it), D415 640×480 mode."""

    width: Annotated[int, Field(ge=64, le=1920)] = 640
    height: Annotated[int, Field(ge=48, le=1080)] = 480
    fx: Positive = 615.0
    fy: Positive = 615.0


class FixedCameraConfig(CameraIntrinsicsConfig):
    """The platform camera as the paper mounts it: R_fix = R_y(rotation_y_deg) of a camera that
    looks straight down, so −60° makes it look forward (+x) and 30° down; then the offset."""

    position: Vec3 = (-0.15, 0.0, 1.15)
    rotation_y_deg: float = -60.0


class EyeInHandCameraConfig(CameraIntrinsicsConfig):
    """The arm camera, between the flange and joint 7: its position and the point it looks at,
    both in the flange frame (z along the approach), and the flange-frame direction of image up."""

    position: Vec3 = (0.049, -0.049, 0.035)
    look_at: Vec3 = (0.0, 0.0, 0.45)
    up: Vec3 = (0.707, -0.707, 0.0)


class CamerasConfig(_Strict):
    fixed: FixedCameraConfig = FixedCameraConfig()
    eih: EyeInHandCameraConfig = EyeInHandCameraConfig()
    rate_hz: Annotated[float, Field(gt=0, le=60)] = 15.0


class NoiseConfig(_Strict):
    """The D415 depth and colour noise (robot.cameras.noise.D415Noise)."""

    enabled: bool = True
    subpixel: Annotated[float, Field(ge=0, le=0.5)] = 0.08
    bias_fraction: Annotated[float, Field(ge=-0.05, le=0.05)] = 0.0
    holes: bool = True
    colour_sigma: Annotated[float, Field(ge=0, le=30)] = 2.0


class CalibrationErrorConfig(_Strict):
    """How far the cell's starting calibration is from the truth (a seeded random direction of
    exactly this size). Perception uses the calibration; only evaluation sees the truth.
    The direction comes from ``mount_seed``, not the world's seed: the cameras are mounted once
    per cell, and a new world (fruit, leaves) does not remount them."""

    mount_seed: int = 0

    fixed_translation_mm: NonNegative = 4.0
    fixed_rotation_deg: NonNegative = 0.5
    eih_translation_mm: NonNegative = 1.5
    eih_rotation_deg: NonNegative = 0.3


class BinConfig(_Strict):
    """An open box on the ground for harvested fruit (outer size, metres)."""

    position: tuple[float, float] = (0.25, -0.50)
    size: tuple[Positive, Positive, Positive] = (0.30, 0.26, 0.14)
    wall: Positive = 0.01


class LightingConfig(_Strict):
    intensity: Annotated[float, Field(gt=0, le=3)] = 1.0
    ambient: Annotated[float, Field(ge=0, le=1)] = 0.25
    azimuth_deg: float = 30.0  # of the key light, about the base z axis
    elevation_deg: Annotated[float, Field(gt=0, le=90)] = 55.0


class Scenario(_Strict):
    """A whole simulated cell. See robot/scenarios/default.toml for every field with comments."""

    name: str = "default"
    description: str = ""
    seed: int = 0
    mocap_noise_mm: NonNegative = 0.2
    robot: RobotConfig = RobotConfig()
    tree: TreeConfig = TreeConfig()
    fruit: FruitConfig = FruitConfig()
    cameras: CamerasConfig = CamerasConfig()
    noise: NoiseConfig = NoiseConfig()
    calibration_error: CalibrationErrorConfig = CalibrationErrorConfig()
    bin: BinConfig = BinConfig()
    lighting: LightingConfig = LightingConfig()

    @model_validator(mode="after")
    def _fruit_reachable(self) -> Scenario:
        check_region_reachable(self.fruit.region_min, self.fruit.region_max)
        return self

    def with_seed(self, seed: int | None) -> Scenario:
        return self if seed is None else self.model_copy(update={"seed": int(seed)})

    def with_robot(self, **changes: object) -> Scenario:
        """This scenario with ``robot`` fields changed (e.g. ``host``, ``rig_port``), validated
        as a file's would be: raises :class:`ScenarioError` naming the field."""
        if not changes:
            return self
        robot = {**self.robot.model_dump(), **changes}
        try:
            return self.model_copy(update={"robot": RobotConfig.model_validate(robot)})
        except ValidationError as e:
            raise ScenarioError(_describe(e, prefix="robot")) from None

    @property
    def nominal_radius(self) -> float:
        """The radius the geometric methods assume, m: the variety's mean (a grower's figure,
        like the paper's 35 mm for its oranges), never one fruit's own."""
        return float(self.fruit.radius_mean)

    @property
    def largest_radius(self) -> float:
        """The variety's largest fruit's largest semi-axis, m: two standard deviations up
        (within ``radius_max``), times the shape's spread (what a grower would say of it)."""
        f = self.fruit
        return min(f.radius_max, f.radius_mean + 2 * f.radius_sd) * (1 + f.axis_spread)


def load_scenario(name_or_path: str | Path | None = None, *, seed: int | None = None) -> Scenario:
    """Load and validate a scenario by shipped name (``default``) or path; ``seed`` overrides."""
    path = resolve_scenario_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"{path}: not UTF-8 text (a TOML file must be): byte {e.object[e.start]:#04x} at "
            f"offset {e.start}"
        ) from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot be read: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as e:
        raise ScenarioError(f"{path}: {_describe(e)}") from None
    return scenario.with_seed(seed)


def resolve_scenario_path(name_or_path: str | Path | None) -> Path:
    if name_or_path is None:
        name_or_path = "default"
    p = Path(name_or_path)
    if p.suffix != ".toml" and not p.exists():
        p = SCENARIO_DIR / f"{name_or_path}.toml"
    if not p.is_file():
        shipped = ", ".join(shipped_scenarios())
        raise ScenarioError(f"scenario {name_or_path!s} not found (shipped: {shipped})")
    return p


def shipped_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _describe(e: ValidationError, prefix: str = "") -> str:
    parts = []
    for err in e.errors():
        loc = ".".join(str(x) for x in (prefix, *err["loc"]) if x != "")
        msg = err["msg"].removeprefix("Value error, ")  # pydantic's wrapping of our own
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(parts)
