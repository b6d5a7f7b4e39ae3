"""The ``sim`` config section: the simulated world's parameters, errors and fault rates."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from wheelarm.config import Section, SimSection

if TYPE_CHECKING:
    from wheelarm.config import Config


class SimFaultConfig(Section):
    """Fault rates of the simulated devices."""

    sonar_dropout_rate: float = Field(0.02, ge=0, le=1)
    sonar_outlier_rate: float = Field(0.01, ge=0, le=1)
    camera_drop_rate: float = Field(0.0, ge=0, le=1, description="fraction of frames lost")


class SimErrorsConfig(Section):
    """How far the simulated true arm and camera differ from the nominal model."""

    link_length_m: float = Field(0.002, ge=0, description="std of DH a/d errors")
    joint_offset_rad: float = Field(0.01, ge=0, description="std of encoder zero errors")
    camera_mount_m: float = Field(0.001, ge=0, description="std of camera mount translation")
    camera_mount_rad: float = Field(0.005, ge=0, description="std of camera mount rotation")
    focal_rel: float = Field(0.01, ge=0, description="relative std of true focal lengths")
    principal_px: float = Field(3.0, ge=0, description="std of true principal point")
    distortion: float = Field(0.02, ge=0, description="std of true k1/k2")
    finger_mount_m: float = Field(0.001, ge=0, description="std of finger mount translation")
    sonar_mount_m: float = Field(0.001, ge=0, description="std of sonar mount translation")
    sonar_mount_rad: float = Field(0.005, ge=0, description="std of sonar mount rotation")


class SimPhotoConfig(Section):
    """A photo of a real panel for ``scene: photo``; each annotated button is pressable."""

    image: str | None = Field(None, description="JPEG or PNG of the panel")
    buttons: str | None = Field(
        None, description="button boxes: Pascal VOC XML, or a JSON list of {label, box}"
    )
    button_diameter_m: float = Field(
        0.025, gt=0.005, le=0.1, description="the photo is scaled so its buttons are this wide"
    )

    @model_validator(mode="after")
    def _readable(self) -> SimPhotoConfig:
        if self.image is not None and self.buttons is not None:
            from wheelarm_sim.photo import read_photo  # cv2 only when a photo is named

            read_photo(self.image, self.buttons)
        return self


class SimConfig(SimSection):
    """The simulated world behind the ``sim`` drivers."""

    camera_fps: float = Field(30.0, gt=0, le=120)
    sonar_hz: float = Field(16.0, gt=0, le=50)
    sonar_noise_m: float = Field(0.003, ge=0)
    sonar_cone_deg: float = Field(15.0, gt=0, lt=90)
    image_noise: float = Field(2.0, ge=0, description="pixel noise std (grey levels)")
    servo_lag_s: float = Field(0.05, ge=0, description="first-order servo time constant")
    servo_watchdog_s: float = Field(
        0.06, gt=0, le=1.0, description="servos stop by themselves this long after the last command"
    )
    backlash_rad: float = Field(0.002, ge=0)
    encoder_ticks_per_rev: int = Field(4096, ge=16)
    button_actuation_n: float = Field(2.0, gt=0, description="force that registers a press")
    button_travel_m: float = Field(0.002, gt=0)
    contact_stiffness_npm: float = Field(2000.0, gt=0, description="finger spring (N/m)")
    fsr_full_scale_n: float = Field(10.0, gt=0)
    fsr_noise: float = Field(0.003, ge=0, description="FSR noise std while loaded (0..1 scale)")
    fsr_contact_on_n: float = Field(0.3, gt=0, description="contact flag sets above this force")
    fsr_contact_off_n: float = Field(0.15, gt=0, description="contact flag clears below this")
    sonar_max_incidence_deg: float = Field(
        35.0, gt=0, lt=90, description="echo lost beyond this angle between beam edge and normal"
    )
    start_joints_rad: list[float] = Field(
        default_factory=lambda: [0.0, 1.755, -2.41, 0.655, 0.0],
        description="joint positions at start (rad)",
    )
    place_joints_rad: list[float] | None = Field(
        None,
        description="joint positions the arm starts at instead, the scene still laid out in "
        "front of start_joints_rad (a benchmark's start pose in a world of the app's own)",
    )
    built_finger_xyz: list[float] | None = Field(
        None,
        description="the finger mount the simulated arm is built to, before its build errors "
        "(null: robot.mounts.finger); the start-up calibration keeps the drawing's here, so "
        "that the mount it measured does not move the simulated finger too",
    )
    physics_dt_s: float = Field(0.002, gt=0, le=0.01, description="physics substep (s)")
    scene: Literal["elevator", "test_pattern", "door", "photo"] = Field(
        "elevator",
        description="elevator panel, a flat high-contrast pattern for tests, a door to knock on, "
        "or a photo of a real panel (sim.photo)",
    )
    panel: Literal["classic", "dense", "any"] = Field(
        "classic",
        description="elevator panels: classic (4-12 distinct buttons), dense (grids of 20-50 "
        "look-alike buttons, stainless, brass or black, with glare), or either by the seed",
    )
    motion_blur: bool = Field(False, description="blur frames by the camera motion")
    render_finger: bool = Field(
        False, description="draw the finger tip marker and rod into the camera image"
    )
    exposure_s: float = Field(0.01, gt=0, le=0.1, description="exposure time for motion blur")
    calibrate_finger: bool = Field(
        True,
        description="wheelarm run measures the simulated finger at start as `wheelarm calibrate "
        "finger` does (false: the configured mount, as on an arm never calibrated)",
    )
    world: str | None = Field(
        None,
        description="Unix socket of a world process (``python -m wheelarm_sim.world_server``) the "
        "sim drivers use instead of a world of their own; needs clock realtime",
    )
    photo: SimPhotoConfig = SimPhotoConfig()
    errors: SimErrorsConfig = SimErrorsConfig()
    faults: SimFaultConfig = SimFaultConfig()

    @model_validator(mode="after")
    def _contact_hysteresis(self) -> SimConfig:
        if self.fsr_contact_off_n >= self.fsr_contact_on_n:
            raise ValueError("fsr_contact_off_n must be below fsr_contact_on_n (hysteresis)")
        if self.scene == "photo" and (self.photo.image is None or self.photo.buttons is None):
            raise ValueError("scene photo needs photo.image and photo.buttons")
        if self.world is not None and self.clock != "realtime":
            raise ValueError("a world process runs on the wall clock: world needs clock realtime")
        return self


def sim_config(config: Config) -> SimConfig:
    """``config.sim`` as the simulator's own section (the plugin registered it)."""
    sim = config.sim
    if not isinstance(sim, SimConfig):
        raise TypeError("config.sim was not validated with the simulator's section model")
    return sim
