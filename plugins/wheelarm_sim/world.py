"""The one simulated world behind the sim drivers: arm, scene, camera, sonar, FSR, faults, truth."""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from wheelarm.config import Config
from wheelarm.drivers import DriverContext, Frame
from wheelarm.geometry import transform_points
from wheelarm.kinematics import ArmModel
from wheelarm_sim.arm import ServoArm, perturbed_model
from wheelarm_sim.contact import ContactModel, Touch
from wheelarm_sim.dense_panel import dense_scene
from wheelarm_sim.door import door_scene
from wheelarm_sim.faults import FaultBoard
from wheelarm_sim.finger_view import finger_overlay
from wheelarm_sim.photo import PhotoPanel, photo_panel, photo_scene, photo_texture, read_photo
from wheelarm_sim.render import Lens, Renderer, max_ray_r2, motion_blur, project
from wheelarm_sim.sample_poses import SamplePoses, sample_index_at
from wheelarm_sim.scene import Scene, build_scene, test_pattern_scene
from wheelarm_sim.sim_config import sim_config
from wheelarm_sim.sonar import measure, true_echo
from wheelarm_sim.textures import panel_texture, wall_texture

if TYPE_CHECKING:
    from wheelarm.clock import Clock

SHARED_KEY = "sim_world"
# (host stall s, bus down, joint state (positions, velocities, torque on, stamp)): see arm_feedback
ArmFeedback = tuple[float | None, bool, tuple[np.ndarray, np.ndarray, bool, float] | None]

# Independent random streams, keyed (seed, stream, index) so that nothing one sensor draws can
# shift what another one sees.
_ARM, _LENS, _SCENE, _WALL, _PANEL, _NOISE_BANK, _PANEL_KIND = range(7)
_FRAME_NOISE, _FRAME_DROP, _SONAR, _FSR = range(10, 14)

DENSE_SHARE = 0.5  # the fraction of seeds that draw a dense panel with sim.panel: any
OUTLIER_FAULT_RATE = 0.3  # outlier fraction while the sonar_outliers fault is active
DROP_FAULT_RATE = 0.5  # frame drop fraction while the camera_drop fault is active
POSE_HISTORY = 64  # frames and pings whose pose is kept for a late renderer or reader
CONTACT_CHECK_MARGIN_M = 0.02  # contact is checked every step once anything is this close
BODY_POINTS_CAMERA = np.array(  # camera housing corners (camera frame) checked for clearance
    [
        [0.0, 0.0, 0.0],
        [0.02, 0.02, 0.0],
        [-0.02, 0.02, 0.0],
        [0.02, -0.02, 0.0],
        [-0.02, -0.02, 0.0],
    ]
)


@dataclass(frozen=True)
class FsrReading:
    """What the FSR circuit reports: normalised force, calibrated newtons, contact flag."""

    force: float
    force_n: float
    contact: bool


class SimWorld:
    """Everything the sim drivers share. Physics integrates lazily up to the clock's "now".

    Time is a fixed grid of ``sim.physics_dt_s`` steps from the world's creation: the state at
    time t is the state after ``floor((t - t0) / dt)`` steps, and a command given at t acts from
    the next step. So under a lockstep clock a seed and a command sequence fix every output.
    """

    def __init__(self, config: Config, clock: Clock) -> None:
        self.config = config
        self.sim = sim = sim_config(config)
        self.clock = clock
        self.seed = sim.seed
        self._lock = threading.RLock()
        self.t0_s = float(clock.now())
        self.dt_s = sim.physics_dt_s
        self.nominal = ArmModel.from_config(config.robot)
        self._check_joints("start_joints_rad", sim.start_joints_rad)
        self.true_model = perturbed_model(self._built_to(), sim, self._rng(_ARM))
        self.servo = ServoArm(self.true_model, sim, np.array(sim.start_joints_rad))
        self.lens = self._true_lens(self._rng(_LENS))
        home_camera = self.true_model.forward(self.servo.link, "camera")
        size = (self.lens.width, self.lens.height)
        self._photo: PhotoPanel | None = None
        if sim.scene == "test_pattern":
            self.scene: Scene = test_pattern_scene(home_camera, self._rng(_SCENE))
        elif sim.scene == "door":
            self.scene = door_scene(self._rng(_SCENE), home_camera)
        elif sim.scene == "photo" and sim.photo.image and sim.photo.buttons:
            photo = read_photo(sim.photo.image, sim.photo.buttons)
            self._photo = photo_panel(photo, sim.photo.button_diameter_m)
            self.scene = photo_scene(
                self._photo, self._rng(_SCENE), home_camera, self.lens.K[0, 0], size
            )
        elif self._dense_panel():
            self.scene = dense_scene(self._rng(_SCENE), home_camera, self.lens.K[0, 0], size)
        else:
            self.scene = build_scene(self._rng(_SCENE), home_camera, self.lens.K[0, 0], size)
        self._renderer: Renderer | None = None
        self.max_ray_r2 = max_ray_r2(self.lens)
        self.contact = ContactModel(self.scene, sim)
        mounts = self.true_model.mounts
        # Finger tip first, then the camera housing corners, the flange and the sonar.
        self._tool_points = np.vstack(
            [
                mounts["finger"][:3, 3],
                transform_points(mounts["camera"], BODY_POINTS_CAMERA),
                np.zeros(3),
                mounts["sonar"][:3, 3],
            ]
        )
        reach = float(
            np.sum(np.abs(self.true_model.a))
            + np.sum(np.abs(self.true_model.d))
            + np.max(np.linalg.norm(self._tool_points, axis=1))
        )
        self._max_tool_speed_mps = float(np.sum(self.true_model.max_speed)) * reach
        self._next_contact_n = 0
        self.faults = FaultBoard()
        self._n = 0
        self._frame_poses = SamplePoses(self.t0_s, sim.camera_fps, self._grid, POSE_HISTORY)
        self._ping_poses = SamplePoses(self.t0_s, sim.sonar_hz, self._grid, POSE_HISTORY)
        self._frames: OrderedDict[int, Frame] = OrderedDict()
        self._last_frame: tuple[int, np.ndarray] | None = None
        self._stuck: FsrReading | None = None
        self._host_stall_s: float | None = None
        # CPU time the world itself used (physics and rendering), so that what the app costs
        # can be told apart from what its stand-in for the hardware costs.
        self._cpu_s = 0.0
        self._contact_flag = False
        if sim.place_joints_rad is not None:
            self._check_joints("place_joints_rad", sim.place_joints_rad)
            # As set_joints after the start: the scene stays where start_joints_rad put it.
            self.servo.teleport(np.array(sim.place_joints_rad, dtype=float))
        self._touch: Touch = self.contact.touch(self._finger_position())
        self._record_samples()

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def shared(cls, context: DriverContext) -> SimWorld:
        """The world of this driver context; the first driver to ask creates it."""
        world = context.shared.get(SHARED_KEY)
        if world is None:
            world = cls(context.config, context.clock)
            context.shared[SHARED_KEY] = world
        if not isinstance(world, SimWorld):
            raise TypeError(f"context.shared[{SHARED_KEY!r}] is not a SimWorld")
        return world

    def _check_joints(self, key: str, values: list[float]) -> None:
        if len(values) != self.nominal.n:
            raise ValueError(
                f"sim.{key} has {len(values)} values, the robot has {self.nominal.n} joints"
            )

    def _built_to(self) -> ArmModel:
        """The model the arm is built to: the nominal one, with ``sim.built_finger_xyz`` as
        its finger when a measured mount has replaced the drawing's in ``robot.mounts``."""
        xyz = self.sim.built_finger_xyz
        if xyz is None:
            return self.nominal
        if len(xyz) != 3:
            raise ValueError(f"sim.built_finger_xyz needs 3 values (got {len(xyz)})")
        mounts = dict(self.nominal.mounts)
        finger = mounts["finger"].copy()
        finger[:3, 3] = xyz
        mounts["finger"] = finger
        return replace(self.nominal, mounts=mounts)

    def _dense_panel(self) -> bool:
        """``sim.panel``: dense, classic, or either by the seed (its own stream, so that the
        seeds that draw a classic panel get exactly the panel ``classic`` gives them)."""
        if self.sim.panel == "any":
            return bool(self._rng(_PANEL_KIND).random() < DENSE_SHARE)
        return self.sim.panel == "dense"

    def _rng(self, stream: int, index: int = 0) -> np.random.Generator:
        return np.random.default_rng(
            np.random.SeedSequence([self.seed & 0xFFFFFFFF, stream, index])
        )

    def _true_lens(self, rng: np.random.Generator) -> Lens:
        cam = self.config.camera_model
        err = self.sim.errors
        fx = cam.fx * (1.0 + rng.normal(0.0, err.focal_rel))
        fy = cam.fy * (1.0 + rng.normal(0.0, err.focal_rel))
        cx = cam.cx + rng.normal(0.0, err.principal_px)
        cy = cam.cy + rng.normal(0.0, err.principal_px)
        dist = np.array(cam.dist, dtype=float)
        dist[:2] += rng.normal(0.0, err.distortion, 2)
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return Lens(K, dist, cam.width, cam.height)

    # -- time and physics ------------------------------------------------------------------

    def now(self) -> float:
        return float(self.clock.now())

    def _grid(self, t_s: float) -> int:
        return max(0, math.floor((t_s - self.t0_s) / self.dt_s + 1e-9))

    @property
    def cpu_s(self) -> float:
        """Thread CPU time spent in the world's physics and rendering since it was built (s)."""
        return self._cpu_s

    def advance(self) -> None:
        """Integrate the physics up to the clock's current time."""
        with self._lock:
            started = time.thread_time()
            try:
                self._advance()
            finally:
                self._cpu_s += time.thread_time() - started

    def _advance(self) -> None:
        target = self._grid(self.now())
        while self._n < target:
            if self.servo.at_rest:
                # Nothing moves: jump, only the samples in between need their (same) pose.
                self._n = target
                self._record_samples()
                break
            self.servo.step(self.dt_s)
            self._n += 1
            flange: np.ndarray | None = None
            if self._n >= self._next_contact_n:
                flange = self.true_model.link_frames(self.servo.link)[-1]
                self._contact_step(flange)
            self._record_samples(flange)

    def _t(self, n: int) -> float:
        return self.t0_s + n * self.dt_s

    def _frame_time(self, k: int) -> float:
        return self._frame_poses.time(k)

    def _record_samples(self, flange: np.ndarray | None = None) -> None:
        """The camera's and the sonar's poses for their samples due by now (``flange``: the
        flange's pose now, if known)."""
        if self._n < min(self._frame_poses.next_n, self._ping_poses.next_n):
            return
        if flange is None:
            flange = self.true_model.link_frames(self.servo.link)[-1]
        mounts = self.true_model.mounts
        self._frame_poses.record(self._n, lambda: flange @ mounts["camera"])
        self._ping_poses.record(self._n, lambda: flange @ mounts["sonar"])

    def _contact_step(self, flange: np.ndarray) -> None:
        """Touch, presses and collisions for this step; far from the wall, plan the next check.

        No tool point moves faster than ``_max_tool_speed_mps``, so with clearance c nothing
        can touch within (c - margin) / speed seconds: those steps need no contact check.
        """
        wall_from_flange = self.scene.base_to_wall @ flange
        local = self._tool_points @ wall_from_flange[:3, :3].T + wall_from_flange[:3, 3]
        self._touch = self.contact.touch_wall(local[0])
        hw, hh = 0.5 * self.scene.plate_size_m[0], 0.5 * self.scene.plate_size_m[1]
        body = local[1:]
        over_plate = (np.abs(body[:, 0]) <= hw) & (np.abs(body[:, 1]) <= hh)
        clearance = float(
            np.min(body[:, 2] - np.where(over_plate, self.scene.plate_thickness_m, 0.0))
        )
        self.contact.update(self._touch, clearance, self._t(self._n))
        nearest = min(clearance, float(local[0, 2]))
        skip = int((nearest - CONTACT_CHECK_MARGIN_M) / (self._max_tool_speed_mps * self.dt_s))
        self._next_contact_n = self._n + 1 + max(0, skip)

    def _finger_position(self) -> np.ndarray:
        return self.true_model.forward(self.servo.link, "finger")[:3, 3]

    # -- arm ------------------------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        return self.nominal.n

    @property
    def coast_s(self) -> float:
        """How long the servos go on after the last command (their watchdog)."""
        return self.sim.servo_watchdog_s

    def info(self) -> dict[str, Any]:
        """What a driver needs to know about the world before it calls it."""
        return {
            "n_joints": self.n_joints,
            "coast_s": self.coast_s,
            "t0_s": self.t0_s,
            "sonar_hz": self.sim.sonar_hz,
        }

    def torque_on(self) -> bool:
        with self._lock:
            return self.servo.torque_on

    def set_joints(self, q_rad: np.ndarray | list[float]) -> None:
        """Teleport the arm (encoder angles); for tests and benchmarks."""
        with self._lock:
            self.advance()
            self.servo.teleport(np.asarray(q_rad, dtype=float))
            self._touch = self.contact.touch(self._finger_position())
            self._next_contact_n = self._n + 1

    def command_velocity(self, qdot_rps: np.ndarray | list[float]) -> bool:
        """Send joint velocities to the servos; False (nothing sent) while the bus is down."""
        with self._lock:
            self.advance()
            if self.faults.active("bus_timeout", self.now()):
                return False
            self.servo.set_command(np.asarray(qdot_rps, dtype=float))
            return True

    def arm_feedback(self) -> ArmFeedback:
        """The arm driver's read of the bus in one call: (host stall, bus down, joint state).

        A pending host stall comes alone (the driver serves it, then reads again); a bus that
        is down returns no state, as a servo that sends no status packet.
        """
        with self._lock:
            stall_s = self.take_host_stall()
            if stall_s is not None:
                return stall_s, False, None
            if self.faults.active("bus_timeout", self.now()):
                return None, True, None
            return None, False, self.joint_state()

    def set_goal_positions(self, q_rad: np.ndarray | list[float]) -> None:
        """Position-mode servos (an emulated bus's goals): goal = clamped q, velocity command 0."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.nominal.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"expected {self.nominal.n} finite joint angles (rad), got {q_rad!r}")
        with self._lock:
            self.advance()
            self.servo.set_goal(q)

    def set_torque(self, on: bool) -> None:
        with self._lock:
            self.advance()
            self.servo.set_torque(on)

    def emergency_stop(self) -> None:
        with self._lock:
            self.advance()
            self.servo.hold()

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """(encoder positions, velocities, torque on, stamp) as the servos report them."""
        with self._lock:
            self.advance()
            return (
                self.servo.encoder(),
                self.servo.encoder_velocity(),
                self.servo.torque_on,
                self._t(self._n),
            )

    def true_joints(self) -> np.ndarray:
        with self._lock:
            self.advance()
            return self.servo.link.copy()

    def true_camera_pose(self) -> np.ndarray:
        with self._lock:
            return self.true_model.forward(self.servo.link, "camera")

    def true_fingertip(self) -> np.ndarray:
        with self._lock:
            return self._finger_position()

    def true_sonar_pose(self) -> np.ndarray:
        with self._lock:
            return self.true_model.forward(self.servo.link, "sonar")

    # -- camera ---------------------------------------------------------------------------

    @property
    def renderer(self) -> Renderer:
        """Textures and rays are built on first use: sensor-only runs never pay for them."""
        if self._renderer is None:
            # Built outside the lock: it takes a few hundred ms and the loop may need the lock.
            wall = wall_texture(self._rng(_WALL), self.scene)
            if self._photo is not None:
                panel, cap_mask = photo_texture(self._photo)
            else:
                panel, cap_mask = panel_texture(self._rng(_PANEL), self.scene)
            noise = 0.0 if self.sim.scene == "test_pattern" else self.sim.image_noise
            renderer = Renderer(
                self.lens, self.scene, wall, panel, cap_mask, noise, self._rng(_NOISE_BANK)
            )
            with self._lock:
                if self._renderer is None:
                    self._renderer = renderer
            self.set_finger_visible(True)
        return self._renderer

    def warm_renderer(self) -> None:
        """Draw the textures now (a few hundred ms), not at the first frame."""
        self.renderer  # noqa: B018

    def set_finger_visible(self, visible: bool) -> None:
        """Draw the finger into later frames or not (it needs ``sim.render_finger`` to show)."""
        renderer = self.renderer
        if not visible:
            renderer.finger = None
        elif self.sim.render_finger:
            mounts = self.true_model.mounts
            renderer.finger = finger_overlay(
                self.lens, np.linalg.inv(mounts["camera"]) @ mounts["finger"]
            )

    def project(
        self, points_base: np.ndarray, camera_pose: np.ndarray | None = None
    ) -> list[tuple[float, float] | None]:
        """True pixels (true lens) of base-frame points; None where not in the image."""
        pose = self.true_camera_pose() if camera_pose is None else camera_pose
        return project(self.lens, self.max_ray_r2, np.asarray(points_base, float), pose)

    def next_frame_choice(self, candidate: int, now_s: float) -> tuple[int, float | None]:
        """The camera's next step from frame ``candidate`` on, at ``now_s``, in one call:
        (k, None) to take frame k now, or (k, t) to look for frame k again at time t (a frozen
        camera or a dropped frame moves on to the next one)."""
        self.advance()
        newest = self.frame_index_at(now_s)
        if newest < candidate:
            return candidate, self.frame_time(candidate)
        if self.camera_frozen() or self.frame_dropped(newest):
            return newest + 1, self.frame_time(newest + 1)
        return newest, None

    def frame_index_at(self, t_s: float) -> int:
        """The newest frame whose capture time is not after ``t_s``."""
        return sample_index_at(t_s, self.t0_s, self.sim.camera_fps)

    def frame_time(self, k: int) -> float:
        return self._frame_time(k)

    def frame_dropped(self, k: int) -> bool:
        rate = self.sim.faults.camera_drop_rate
        if self.faults.active("camera_drop", self.now()):
            rate = max(rate, DROP_FAULT_RATE)
        return bool(rate > 0 and self._rng(_FRAME_DROP, k).random() < rate)

    def camera_frozen(self) -> bool:
        return self.faults.active("camera_freeze", self.now())

    def cached_frame(self, k: int) -> Frame | None:
        return self._frames.get(k)

    def render_frame(self, k: int) -> Frame:
        """Render frame ``k`` from its recorded pose (blocking: run it off the loop)."""
        with self._lock:
            self.advance()
            pose = self._frame_poses.get(k)
            previous = self._frame_poses.get(k - 1)
        if pose is None:
            raise ValueError(f"frame {k} is not available (too old or in the future)")
        started = time.thread_time()
        image = self.renderer.render(pose, self._rng(_FRAME_NOISE, k))
        if self.sim.motion_blur and previous is not None:
            fraction = self.sim.exposure_s * self.sim.camera_fps
            image = motion_blur(image, self.renderer, previous, pose, fraction)
        frame = Frame(k, self._frame_time(k), image)
        with self._lock:
            self._cpu_s += time.thread_time() - started
            self._frames[k] = frame
            while len(self._frames) > 4:
                self._frames.popitem(last=False)
            if self._last_frame is None or k >= self._last_frame[0]:
                self._last_frame = (k, pose)
        return frame

    def render_now(self) -> np.ndarray:
        """A noiseless image from the current true pose (tests and benchmarks)."""
        with self._lock:
            self.advance()
            pose = self.true_camera_pose()
        return self.renderer.render(pose, None)

    # -- sonar ----------------------------------------------------------------------------

    def sonar_sample_index_at(self, t_s: float) -> int:
        return sample_index_at(t_s, self.t0_s, self.sim.sonar_hz)

    def sonar_sample_time(self, k: int) -> float:
        return self._ping_poses.time(k)

    def sonar_reading(self, k: int) -> tuple[float | None, str]:
        """Ping ``k``, measured with the arm where it was at the ping's time (where it is now
        for a ping not due yet or too old to be kept)."""
        with self._lock:
            self.advance()
            pose = self._ping_poses.get(k)
            now = self.now() if pose is None else self._ping_poses.time(k)
            echo = true_echo(
                self.scene,
                self.true_sonar_pose() if pose is None else pose,
                self.sim.sonar_cone_deg,
                self.sim.sonar_max_incidence_deg,
            )
            faults = self.sim.faults
            dropout = 1.0 if self.faults.active("sonar_dropout", now) else faults.sonar_dropout_rate
            outliers = faults.sonar_outlier_rate
            if self.faults.active("sonar_outliers", now):
                outliers = max(outliers, OUTLIER_FAULT_RATE)
            return measure(echo, self._rng(_SONAR, k), self.sim.sonar_noise_m, dropout, outliers)

    def sonar_true_range(self) -> float | None:
        with self._lock:
            self.advance()
            return true_echo(
                self.scene,
                self.true_sonar_pose(),
                self.sim.sonar_cone_deg,
                self.sim.sonar_max_incidence_deg,
            ).range_m

    # -- contact --------------------------------------------------------------------------

    def fsr_reading(self) -> FsrReading:
        with self._lock:
            self.advance()
            if self._stuck is not None and self.faults.active("contact_stuck", self.now()):
                return self._stuck
            self._stuck = None
            return self._fsr_now()

    def _fsr_now(self) -> FsrReading:
        sim = self.sim
        force_n = self._touch.force_n
        if force_n > 0:
            # A loaded FSR is noisy; an unloaded one is an open circuit and reads exactly 0.
            noise = sim.fsr_noise * float(self._rng(_FSR, self._n).normal())
            force = float(np.clip(force_n / sim.fsr_full_scale_n + noise, 0.0, 1.0))
        else:
            force = 0.0
        measured_n = force * sim.fsr_full_scale_n
        if self._contact_flag:
            self._contact_flag = measured_n >= sim.fsr_contact_off_n
        else:
            self._contact_flag = measured_n > sim.fsr_contact_on_n
        return FsrReading(force, measured_n, self._contact_flag)

    def true_force_n(self) -> float:
        with self._lock:
            self.advance()
            return self._touch.force_n

    # -- faults ---------------------------------------------------------------------------

    def inject_fault(self, kind: str, duration_s: float | None = None) -> None:
        """Start a fault now for ``duration_s`` (None: until ``clear_faults``)."""
        if kind == "host_stall" and duration_s is None:
            raise ValueError("a host_stall needs duration_s: how long the computer stalls")
        with self._lock:
            self.advance()
            self.faults.inject(kind, self.now(), duration_s)
            if kind == "host_stall":
                self._host_stall_s = duration_s
            if kind == "bus_timeout":
                self.servo.hold()
            if kind == "contact_stuck":
                self._stuck = self._fsr_now()

    def clear_faults(self) -> None:
        with self._lock:
            self.faults.clear()
            self._stuck = None
            self._host_stall_s = None

    def take_host_stall(self) -> float | None:
        """The injected host stall (s) for the arm driver to serve, once; None when none."""
        with self._lock:
            stall, self._host_stall_s = self._host_stall_s, None
            return stall

    def fault_active(self, kind: str) -> bool:
        return self.faults.active(kind, self.now())

    def describe_faults(self, *kinds: str) -> str:
        return self.faults.describe(kinds, self.now())

    # -- ground truth ---------------------------------------------------------------------

    def button_centers_base(self) -> np.ndarray:
        return np.array(
            [self.scene.to_base(self.scene.button_center_wall(b)) for b in self.scene.buttons]
        ).reshape(-1, 3)

    def truth(self) -> dict[str, Any]:
        """Ground truth as served by ``/api/sim/truth`` (JSON-serialisable)."""
        with self._lock:
            self.advance()
            camera = self.true_camera_pose()
            frame_seq, frame_pose = self._last_frame if self._last_frame else (None, camera)
            centers = self.button_centers_base()
            pixels = self.project(centers, frame_pose)
            log = self.contact.log
            now_s = self._t(self._n)
            return {
                "time_s": self.now(),
                "camera_pose_base": camera.tolist(),
                "fingertip_base_m": self._finger_position().tolist(),
                "joints_rad": self.servo.link.tolist(),
                "frame_seq": frame_seq,
                "buttons": [
                    {
                        "id": b.id,
                        "label": b.label,
                        "center_base_m": centers[i].tolist(),
                        "radius_m": b.radius_m,
                        "pixel": _as_list(pixels[i]),
                    }
                    for i, b in enumerate(self.scene.buttons)
                ],
                "presses": [p.as_dict(now_s) for p in log.presses],
                "contacts": [c.as_dict(now_s) for c in log.contacts],
                "max_force_n": log.max_force_n,
                "max_depth_m": log.max_depth_m,
                "cpu_s": self._cpu_s,
                "watchdog_trips": self.servo.watchdog_trips,
                "force_n": self._touch.force_n,
                "collisions": [dict(c) for c in log.collisions],
                "wall": {
                    "point_base_m": self.scene.origin_base.tolist(),
                    "normal_base": self.scene.normal_base.tolist(),
                    "plate_size_m": list(self.scene.plate_size_m),
                    "plate_corners_base_m": [
                        self.scene.to_base(c).tolist() for c in self.scene.plate_corners_wall()
                    ],
                },
                "faults": self.faults.snapshot(self.now()),
                "door": self._door_truth(),
            }

    def _door_truth(self) -> dict[str, Any] | None:
        door = self.scene.door
        if door is None:
            return None
        u, v = door.handle_uv_m
        return {
            "leaf_corners_base_m": [
                self.scene.to_base(c).tolist() for c in door.leaf_corners_wall()
            ],
            "handle_base_m": self.scene.to_base(np.array([u, v, 0.0])).tolist(),
            "frame_width_m": door.frame_width_m,
        }


def _as_list(pixel: tuple[float, float] | None) -> list[float] | None:
    return None if pixel is None else [pixel[0], pixel[1]]
