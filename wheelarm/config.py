"""Validated configuration: pydantic models, YAML loading with line numbers, overrides."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Literal, get_args

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidatorFunctionWrapHandler,
    field_validator,
    model_validator,
)

from wheelarm.config_yaml import line_map, parse_document, read_text
from wheelarm.errors import ConfigError

Vec3 = tuple[float, float, float]


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, assignment is validated."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class JointConfig(Section):
    """One revolute joint in standard (distal) Denavit–Hartenberg form."""

    a: float = Field(description="link length along x_i (m)")
    alpha: float = Field(description="link twist about x_i (rad)")
    d: float = Field(description="link offset along z_(i-1) (m)")
    theta_offset: float = Field(0.0, description="added to the joint angle (rad)")
    min: float = Field(description="lower joint limit (rad)")
    max: float = Field(description="upper joint limit (rad)")
    max_speed: float = Field(gt=0, description="joint speed limit (rad/s)")
    max_accel: float = Field(8.0, gt=0, description="joint acceleration limit (rad/s^2)")

    @model_validator(mode="after")
    def _limits_ordered(self) -> JointConfig:
        if self.min >= self.max:
            raise ValueError(f"min ({self.min}) must be below max ({self.max})")
        return self


class MountConfig(Section):
    """Pose of a tool frame in the flange frame; R = Rz(yaw) Ry(pitch) Rx(roll)."""

    xyz: Vec3 = Field(description="position in the flange frame (m)")
    rpy: Vec3 = Field(description="roll, pitch, yaw (rad)")


class MountsConfig(Section):
    """Where the camera, finger tip and sonar sit on the last link."""

    camera: MountConfig
    finger: MountConfig
    sonar: MountConfig


class RobotConfig(Section):
    """Nominal arm model: kinematics, limits, tool mounts, Cartesian speed limit."""

    joints: list[JointConfig] = Field(min_length=2, max_length=7)
    mounts: MountsConfig
    max_tip_speed_mps: float = Field(0.25, gt=0, le=0.5, description="finger tip speed limit")
    joint_margin_rad: float = Field(0.1, ge=0, description="keep this far inside joint limits")


class DriverConfig(BaseModel):
    """``driver:`` names the plugin; every other key is that driver's own option."""

    model_config = ConfigDict(extra="allow")

    driver: str = Field(description="entry-point name of the driver")

    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class DriversConfig(Section):
    """The four hardware drivers."""

    camera: DriverConfig = DriverConfig(driver="sim")
    range: DriverConfig = DriverConfig(driver="sim")
    contact: DriverConfig = DriverConfig(driver="sim")
    arm: DriverConfig = DriverConfig(driver="sim")


class CameraModelConfig(Section):
    """Nominal pinhole intrinsics and OpenCV distortion (k1, k2, p1, p2, k3)."""

    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fx: float = Field(500.0, gt=0)
    fy: float = Field(500.0, gt=0)
    cx: float = 319.5
    cy: float = 239.5
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _centre_inside(self) -> CameraModelConfig:
        if not (0 <= self.cx < self.width and 0 <= self.cy < self.height):
            raise ValueError(f"principal point ({self.cx}, {self.cy}) lies outside the image")
        return self


class PtamConfig(Section):
    """The PTAM-style mapper: initialisation gates, tracking, keyframes, bundle adjustment."""

    init_corners: int = Field(500, ge=50, description="corners followed during initialisation")
    init_corner_spacing_px: float = Field(10.0, gt=0, description="min distance between corners")
    corner_quality: float = Field(
        0.05, gt=0, lt=1, description="Shi-Tomasi threshold vs the strongest in its grid cell"
    )
    init_fb_max_px: float = Field(1.0, gt=0, description="LK forward-backward error limit")
    init_min_disparity_px: float = Field(15.0, gt=0, description="median disparity to try")
    init_ransac_px: float = Field(2.0, gt=0, description="homography MAGSAC threshold")
    init_min_inliers: int = Field(60, ge=8, description="points the initial map needs")
    init_min_inlier_ratio: float = Field(0.7, gt=0, le=1, description="homography inlier share")
    init_min_parallax_deg: float = Field(1.0, gt=0, description="median triangulation angle")
    init_max_prior_rotation_deg: float = Field(3.0, gt=0, description="vs the arm's rotation")
    init_max_prior_direction_deg: float = Field(25.0, gt=0, description="vs the arm's direction")
    init_max_rms_px: float = Field(1.5, gt=0, description="two-view reprojection RMS limit")
    init_depth: float = Field(1.0, gt=0, description="mean initial depth (map units)")
    track_points: int = Field(200, ge=20, description="map points measured per frame at most")
    lk_window_px: int = Field(11, ge=5, le=41, description="LK window side (px)")
    lk_levels: int = Field(2, ge=0, le=5, description="LK pyramid levels above the base")
    lk_max_error: float = Field(20.0, gt=0, description="LK patch error limit (grey levels)")
    inlier_px: float = Field(3.0, gt=0, description="reprojection error of a found point")
    good_ratio: float = Field(0.5, gt=0, le=1, description="found/attempted for GOOD")
    lost_ratio: float = Field(0.25, ge=0, le=1, description="LOST below, unless many found")
    min_good_points: int = Field(40, ge=6, description="found points needed for GOOD")
    min_points: int = Field(15, ge=6, description="found points below = LOST")
    lost_frames: int = Field(3, ge=1, description="LOST frames before relocalising")
    keyframe_min_frames: int = Field(20, ge=1, description="frames between keyframes")
    keyframe_min_baseline: float = Field(0.1, gt=0, description="nearest keyframe / depth")
    new_points_per_keyframe: int = Field(200, ge=0, description="corners tried per keyframe")
    ba_iterations: int = Field(15, ge=1, description="local bundle adjustment iterations")
    global_ba_iterations: int = Field(30, ge=0, description="global BA iterations (0 = off)")
    ba_huber_px: float = Field(2.0, gt=0, description="Huber threshold of BA residuals")
    velocity_decay: float = Field(0.9, ge=0, le=1, description="motion model decay per frame")
    stale_s: float = Field(0.5, gt=0, description="no frame for this long = LOST")

    @model_validator(mode="after")
    def _ratios_ordered(self) -> PtamConfig:
        if self.lost_ratio >= self.good_ratio:
            raise ValueError("lost_ratio must be below good_ratio")
        if self.min_points > self.min_good_points:
            raise ValueError("min_points must not exceed min_good_points")
        if self.lk_window_px % 2 == 0:
            raise ValueError("lk_window_px must be odd")
        return self


class VisionConfig(Section):
    """Target tracking, mapping and scale estimation."""

    roi_size_px: int = Field(96, ge=24, le=320, description="side of the template around a touch")
    search_window_px: int = Field(200, ge=64, description="side of the per-frame SIFT window")
    ratio_test: float = Field(0.75, gt=0, lt=1, description="Lowe's ratio for FLANN matches")
    min_inliers: int = Field(8, ge=4, description="homography inliers to count as tracked")
    snap_radius_px: float = Field(30.0, ge=0, description="tap snaps to a button blob this near")
    sonar_sigma_m: float = Field(0.003, gt=0, description="sonar noise for eq. 4")
    visual_sigma: float = Field(0.01, gt=0, description="map depth noise for eq. 4 (map units)")
    scale_min_samples: int = Field(8, ge=1, description="samples before the scale is trusted")
    max_incidence_deg: float = Field(20.0, gt=0, lt=90, description="reject oblique sonar")
    ransac_reproj_px: float = Field(2.0, gt=0, description="homography RANSAC inlier threshold")
    sonar_cone_deg: float = Field(15.0, gt=0, lt=90, description="sonar full beam angle (deg)")
    max_range_jump_m: float = Field(0.03, gt=0, description="sonar/map disagreement = jump")
    scale_gate_rel: float = Field(0.1, gt=0, le=1, description="drop λ_i this far from median")
    plane_inlier_rel: float = Field(0.01, gt=0, lt=1, description="plane RANSAC tol / depth")
    min_plane_points: int = Field(12, ge=3, description="map points needed for the ROI plane")
    layer_radius_px: float = Field(12.0, ge=0, description="points this near define the step")
    sift_max_side_px: int = Field(200, ge=32, description="search window shrunk to this for SIFT")
    redetect_scale: float = Field(
        0.7, gt=0, le=1, description="full-frame re-detection searches the frame resampled by this"
    )
    max_keyframes: int = Field(15, ge=2)
    max_map_points: int = Field(
        3000, ge=100, description="the map keeps at most this many points (the best observed)"
    )
    ptam: PtamConfig = PtamConfig()


class ControlConfig(Section):
    """Control loop, PBVS gains, resolved-rate limits and jogging."""

    rate_hz: float = Field(50.0, ge=50, le=500, description="PBVS loop and servo writer rate")
    command_timeout_s: float = Field(0.1, gt=0, description="stale twist halts the arm")
    target_timeout_s: float = Field(
        0.3, gt=0, le=1.0, description="a vision target older than this halts a PBVS approach"
    )
    slow_vision_timeout_s: float = Field(
        1.0, gt=0, le=2.0, description="with slow vision, targets up to this old still drive"
    )
    blind_travel_m: float = Field(
        0.04, gt=0, le=0.1, description="the most the finger moves between two vision targets"
    )
    jog_timeout_s: float = Field(0.3, gt=0, le=2.0, description="deadman for a jog command")
    jog_linear_speed_mps: float = Field(0.05, gt=0, description="full-stick translation speed")
    jog_angular_speed_rps: float = Field(0.4, gt=0, description="full-stick rotation speed")
    kp: float = Field(1.5, ge=0, description="PBVS proportional gain (1/s)")
    ki: float = Field(0.1, ge=0, description="PBVS integral gain (1/s^2)")
    kd: float = Field(0.05, ge=0, description="PBVS derivative gain (-)")
    orientation_gain: float = Field(1.0, ge=0, description="axis-alignment gain (1/s)")
    singularity_slowdown: float = Field(17.0, gt=1, description="condition number to slow")
    singularity_halt: float = Field(30.0, gt=1, description="condition number to halt")
    min_approach_speed_mps: float = Field(0.005, ge=0, description="floor for the PBVS tail")
    converged_m: float = Field(0.0005, gt=0, description="position error counted as arrived")
    converged_rad: float = Field(0.01, gt=0, description="axis error counted as arrived")
    integral_limit_mps: float = Field(
        0.005, ge=0, description="anti-windup: the integral term never adds more than this (m/s)"
    )
    integral_zone_m: float = Field(
        0.01, ge=0, description="the PID integrates only this close to the goal (m)"
    )
    derivative_filter_s: float = Field(
        0.05, ge=0, description="time constant of the derivative's low-pass filter (s)"
    )
    start_blend_rate: float = Field(
        4.0, gt=0, description="continuous start: the initial mismatch decays as exp(-rate·t) (1/s)"
    )
    angular_weight_m: float = Field(
        0.2, gt=0, description="length that turns rotation rates into speeds for conditioning (m)"
    )
    speed_headroom: float = Field(
        0.1, ge=0, lt=0.5, description="fraction of robot.max_tip_speed_mps kept for model error"
    )
    backoff_m: float = Field(
        0.01, gt=0, le=0.05, description="too much force: the finger backs off this far (m)"
    )
    backoff_speed_mps: float = Field(
        0.03, gt=0, le=0.1, description="speed of that back-off along the finger axis (m/s)"
    )

    @model_validator(mode="after")
    def _halt_above_slowdown(self) -> ControlConfig:
        if self.singularity_halt <= self.singularity_slowdown:
            raise ValueError("singularity_halt must be above singularity_slowdown")
        if self.slow_vision_timeout_s < self.target_timeout_s:
            raise ValueError("slow_vision_timeout_s must not be below target_timeout_s")
        return self


class TaskConfig(Section):
    """The press task: standoff, guarded press, force limits, failure bounds."""

    standoff_m: float = Field(0.05, gt=0, description="finger to button before the press")
    press_speed_mps: float = Field(0.02, gt=0, le=0.05, description="guarded approach speed")
    push_speed_mps: float = Field(
        0.01, gt=0, le=0.05, description="the press stroke's speed after the first touch"
    )
    contact_search_m: float = Field(
        0.004, gt=0, description="abort if no contact this far past the expected surface"
    )
    press_travel_m: float = Field(
        0.005, gt=0, description="after the first touch, push at most this far for the force"
    )
    press_force_n: float = Field(3.0, gt=0, description="stop pushing at this force")
    max_force_n: float = Field(8.0, gt=0, description="absolute force limit; abort above")
    hold_s: float = Field(0.3, ge=0, description="hold at press force")
    lost_timeout_s: float = Field(2.0, gt=0, description="relocalise this long, then abort")
    on_client_disconnect: Literal["continue", "stop"] = "continue"

    @model_validator(mode="after")
    def _press_below_max(self) -> TaskConfig:
        if self.press_force_n >= self.max_force_n:
            raise ValueError("press_force_n must be below max_force_n")
        if self.contact_search_m > self.press_travel_m:
            # With a dead sensor the search is all the travel past the surface there is.
            raise ValueError("contact_search_m must not exceed press_travel_m")
        return self


class WebConfig(Section):
    """The HTTP server for the phone GUI."""

    host: str = "0.0.0.0"
    port: int = Field(8080, ge=0, le=65535)
    token: str | None = Field(None, description="pairing token; random when unset")
    stream_fps: float = Field(15.0, gt=0, le=60, description="WebSocket frames/s per client")
    jpeg_quality: int = Field(80, ge=10, le=100)
    max_message_bytes: int = Field(4096, ge=256)
    max_messages_per_s: float = Field(60.0, gt=0)
    allowed_origins: list[str] = Field(default_factory=list, description="extra WS origins")


class SimSection(Section):
    """The ``sim`` section as the core reads it: the clock and the seed of every random draw.

    The simulator plugin registers the whole section (its world's parameters) as a subclass;
    ``Config`` validates ``sim`` with that model when the plugin is installed.
    """

    seed: int = 1
    clock: Literal["realtime", "lockstep"] = "realtime"


def _sim_section() -> SimSection:
    from wheelarm.extensions import config_section

    model = config_section("sim", SimSection)
    return model()


class Config(Section):
    """The whole configuration file."""

    robot: RobotConfig
    drivers: DriversConfig = DriversConfig()
    camera_model: CameraModelConfig = CameraModelConfig()
    vision: VisionConfig = VisionConfig()
    control: ControlConfig = ControlConfig()
    task: TaskConfig = TaskConfig()
    web: WebConfig = WebConfig()
    sim: SimSection = Field(default_factory=_sim_section)

    @field_validator("sim", mode="wrap")
    @classmethod
    def _plugin_sim(cls, value: Any, handler: ValidatorFunctionWrapHandler) -> SimSection:
        # The plugin's model, so that its keys are checked (and typed) like the core's.
        from wheelarm.extensions import config_section

        model = config_section("sim", SimSection)
        if isinstance(value, model):
            return value
        if isinstance(value, BaseModel):
            value = value.model_dump()
        section: SimSection = model.model_validate(value)
        return section

    @field_validator("robot")
    @classmethod
    def _finite_robot(cls, robot: RobotConfig) -> RobotConfig:
        for i, j in enumerate(robot.joints):
            if not all(math.isfinite(v) for v in (j.a, j.alpha, j.d, j.theta_offset)):
                raise ValueError(f"joint {i} has a non-finite DH parameter")
        return robot


def _set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node: Any = data
    for key in keys[:-1]:
        if isinstance(node, list):
            node = node[int(key)]
            continue
        if key not in node or not isinstance(node[key], dict | list):
            node[key] = {}
        node = node[key]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model an annotation holds (itself, a list's item, an Optional's value)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in get_args(annotation):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def _keys_at(model: type[BaseModel], path: tuple[str | int, ...]) -> list[str]:
    """The keys a section at ``path`` (below ``model``) accepts; empty when unknown."""
    from wheelarm.extensions import config_section

    annotation: Any = model
    for part in path:
        if isinstance(part, int):
            continue  # a list item: the same annotation holds its model
        section = _model_in(annotation)
        if section is None or part not in section.model_fields:
            return []
        annotation = section.model_fields[part].annotation
    section = _model_in(annotation)
    if section is SimSection:
        section = config_section("sim", SimSection)
    return list(section.model_fields) if section is not None else []


def _plain_message(err: Any, model: type[BaseModel]) -> str:
    """pydantic's message in a user's words: no class names, a suggestion for a typo."""
    if err["type"] == "extra_forbidden":
        key = str(err["loc"][-1])
        known = _keys_at(model, tuple(err["loc"][:-1]))
        close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
        if close:
            return f"unknown key (did you mean {close[0]!r}?)"
        if known and len(known) <= 12:
            return f"unknown key (this section has: {', '.join(known)})"
        return "unknown key"
    if err["type"] in ("model_type", "model_attributes_type", "dict_type"):
        return "should be a section of keys and values, not a single value"
    return str(err["msg"]).removeprefix("Value error, ")


def _format_errors(
    exc: ValidationError,
    source: str,
    lines: dict[tuple[str | int, ...], int],
    overridden: dict[str, str],
    prefix: tuple[str | int, ...] = (),
    model: type[BaseModel] | None = None,
) -> list[str]:
    messages = []
    for err in exc.errors():
        loc = (*prefix, *err["loc"])
        dotted = ".".join(str(p) for p in loc) or "(top level)"
        message = _plain_message(err, model or Config)
        got = "" if err["type"] == "missing" else f" (got {_short(err.get('input'))})"
        messages.append(f"{error_source(loc, source, lines, overridden)}: {dotted}: {message}{got}")
    return messages


def error_source(
    loc: tuple[str | int, ...],
    source: str,
    lines: dict[tuple[str | int, ...], int],
    overridden: dict[str, str],
) -> str:
    """Where the value at ``loc`` came from: ``--set KEY=VALUE`` that set it, else FILE:LINE."""
    dotted = ".".join(str(p) for p in loc)
    # The --set that set this value, a section around it, or a key inside it.
    override = next(
        (
            k
            for k in overridden
            if dotted == k or dotted.startswith(k + ".") or k.startswith(dotted + ".")
        ),
        None,
    )
    if override is not None:
        return f"--set {override}={overridden[override]}"
    probe = loc
    while probe and probe not in lines:
        probe = probe[:-1]
    return f"{source}:{lines.get(probe, 1)}"


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``dotted.path=VALUE`` and parse VALUE as YAML."""
    if "=" not in text:
        raise ConfigError([f"--set {text}: expected dotted.path=VALUE"])
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError([f"--set {text}: empty key"])
    try:
        return key, yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError([f"--set {text}: VALUE is not valid YAML ({exc})"]) from exc


def load_config(path: str | Path, overrides: Sequence[str] | Iterable[str] = ()) -> Config:
    """Read, override and validate a config file; raise ConfigError listing every problem."""
    path = Path(path)
    source = str(path)
    data, root = parse_document(read_text(path), source)
    lines = line_map(root)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError([f"{source}:1: (top level): expected a mapping of sections"])
    overridden: dict[str, str] = {}
    problems: list[str] = []
    for text_override in overrides:
        try:
            key, value = parse_override(text_override)
            _set_path(data, key, value)
            overridden[key] = text_override.split("=", 1)[1]
        except ConfigError as exc:
            problems.extend(exc.messages)
        except (IndexError, ValueError, TypeError):
            problems.append(f"--set {text_override}: no such list item")
    if problems:
        raise ConfigError(problems)
    config: Config | None = None
    try:
        config = Config.model_validate(data)
    except ValidationError as exc:
        problems.extend(_format_errors(exc, source, lines, overridden))
    try:
        drivers = (
            config.drivers if config else DriversConfig.model_validate(data.get("drivers", {}))
        )
    except ValidationError:
        drivers = None  # already reported through the whole-config validation above
    if drivers is not None:
        from wheelarm.drivers import validate_driver_options

        problems.extend(validate_driver_options(drivers, source, lines, overridden))
    if problems or config is None:
        raise ConfigError(problems)
    return config


def format_validation_errors(
    exc: ValidationError,
    source: str,
    lines: dict[tuple[str | int, ...], int],
    overridden: dict[str, str],
    prefix: tuple[str | int, ...],
    model: type[BaseModel] | None = None,
) -> list[str]:
    """Public wrapper so driver option errors read exactly like config errors."""
    return _format_errors(exc, source, lines, overridden, prefix, model)
