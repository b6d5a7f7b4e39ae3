"""End-to-end press benchmark: seeded lockstep-simulator trials, each touched as the GUI does."""

from __future__ import annotations

import asyncio
import logging
import math
import multiprocessing
import os
import sys
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from wheelarm.clock import LockstepClock
from wheelarm.config import Config
from wheelarm.errors import TargetRejectedError
from wheelarm.extensions import SimulatedWorld, load_simulator
from wheelarm.kinematics import ArmModel
from wheelarm.reach import solve_press_pose

DISTANCE_RANGE_M = (0.30, 0.50)  # camera to the point it looks at on the panel
VIEW_TILT_MAX_RAD = math.radians(15.0)  # view direction off the panel normal
AIM_SPREAD = 0.35  # aim point spread over the plate, as a fraction of its half size
EDGE_MARGIN_PX = 64.0  # the target's template (96 px) and some motion must fit in the image
CAMERA_IK_TOLERANCE_M = 1e-3
CAMERA_IK_TOLERANCE_RAD = 0.01
POSE_ATTEMPTS = 200
SETTLE_S = 0.5  # frames arrive and the sensors fill before the touch
PLACED_FRAMES = 3  # frame periods between placing the arm and starting the app
STEP_S = 0.1  # the bench advances simulated time in these steps
BUDGET_S = 40.0  # simulated time from the touch before a trial counts as timed out
MAX_WORKERS = 2

log = logging.getLogger(__name__)

# random: a fresh pose per trial (the benchmark); home: sim.start_joints_rad, the view the
# simulator lays its panel out for (to tell start-pose effects from the rest).
StartKind = Literal["random", "home"]


class StartPoseError(RuntimeError):
    """No start pose with the panel and a button in view could be found for this seed."""


@dataclass(frozen=True)
class StartPose:
    """Where a trial starts: joint angles, view distance to the panel and tilt off its normal."""

    q: np.ndarray
    distance_m: float
    tilt_rad: float


def camera_ik(
    model: ArmModel,
    q_start: np.ndarray,
    position_m: np.ndarray,
    axis: np.ndarray,
    margin_rad: float,
    iterations: int = 300,
) -> tuple[np.ndarray, float, float]:
    """Joint angles putting the camera at ``position_m`` with its optical axis along ``axis``.

    Damped least squares on the position and the two tilts of the optical axis (the roll about
    it is the one thing a 5-joint arm cannot choose). Returns (q, position error m, axis error
    rad).
    """
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    lo, hi = model.q_min + margin_rad, model.q_max - margin_rad
    q = np.clip(np.asarray(q_start, dtype=float), lo, hi)
    damping = 1e-4
    for _ in range(iterations):
        err, pose = _camera_error(model, q, position_m, axis)
        if np.linalg.norm(err[:3]) < 1e-5 and np.linalg.norm(err[3:]) < 1e-5:
            break
        jac = model.jacobian(q, "camera", expressed_in="base")
        omega_cam = pose[:3, :3].T @ jac[3:]
        j5 = np.vstack([jac[:3], omega_cam[:2]])
        step = j5.T @ np.linalg.solve(j5 @ j5.T + damping * np.eye(5), err)
        norm = float(np.linalg.norm(step))
        if norm > 0.2:
            step *= 0.2 / norm
        q = np.clip(q + step, lo, hi)
    err, _ = _camera_error(model, q, position_m, axis)
    axis_err = float(np.arcsin(min(1.0, float(np.linalg.norm(err[3:])))))
    return q, float(np.linalg.norm(err[:3])), axis_err


def _camera_error(
    model: ArmModel, q: np.ndarray, position_m: np.ndarray, axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    pose = model.forward(q, "camera")
    tilt_cam = pose[:3, :3].T @ np.cross(pose[:3, 2], axis)
    return np.concatenate([position_m - pose[:3, 3], tilt_cam[:2]]), pose


def choose_start(
    config: Config, truth: dict[str, Any], q_home: np.ndarray, rng: np.random.Generator
) -> StartPose:
    """A camera pose 30–50 cm from the panel, looking at a point on it, that the arm reaches.

    Drawn on the nominal model (the bench knows the arm no better than the app does); the
    caller checks what the true camera then sees.
    """
    model = ArmModel.from_config(config.robot)
    wall = truth["wall"]
    origin = np.asarray(wall["point_base_m"], dtype=float)
    normal = np.asarray(wall["normal_base"], dtype=float)
    corners = np.asarray(wall["plate_corners_base_m"], dtype=float)
    u_axis = corners[1] - corners[0]
    u_axis /= np.linalg.norm(u_axis)
    v_axis = corners[0] - corners[3]
    v_axis /= np.linalg.norm(v_axis)
    half_w, half_h = (0.5 * s for s in wall["plate_size_m"])
    margin = config.robot.joint_margin_rad
    for _ in range(POSE_ATTEMPTS):
        aim = (
            origin
            + u_axis * rng.uniform(-AIM_SPREAD, AIM_SPREAD) * half_w
            + v_axis * rng.uniform(-AIM_SPREAD, AIM_SPREAD) * half_h
        )
        distance = float(rng.uniform(*DISTANCE_RANGE_M))
        # Uniform over the spherical cap of the allowed tilt.
        tilt = math.acos(1.0 - rng.uniform() * (1.0 - math.cos(VIEW_TILT_MAX_RAD)))
        azimuth = float(rng.uniform(0.0, 2.0 * math.pi))
        toward_camera = normal * math.cos(tilt) + (
            u_axis * math.cos(azimuth) + v_axis * math.sin(azimuth)
        ) * math.sin(tilt)
        position = aim + distance * toward_camera
        q, pos_err, axis_err = camera_ik(model, q_home, position, -toward_camera, margin)
        if pos_err > CAMERA_IK_TOLERANCE_M or axis_err > CAMERA_IK_TOLERANCE_RAD:
            continue
        return StartPose(q, distance, tilt)
    raise StartPoseError(f"no reachable start pose in {POSE_ATTEMPTS} attempts")


def _describe_start(truth: dict[str, Any], q: np.ndarray) -> StartPose:
    """The view distance and tilt of the camera pose in ``truth``."""
    camera = np.asarray(truth["camera_pose_base"], dtype=float)
    normal = np.asarray(truth["wall"]["normal_base"], dtype=float)
    point = np.asarray(truth["wall"]["point_base_m"], dtype=float)
    axis = camera[:3, 2]
    depth = float((point - camera[:3, 3]) @ normal / (axis @ normal))
    tilt = math.acos(min(1.0, float(-axis @ normal)))
    return StartPose(q, depth, tilt)


def visible_targets(config: Config, truth: dict[str, Any], q: np.ndarray) -> list[int]:
    """Buttons whose true pixel lies well inside the image and that the finger can press."""
    cam = config.camera_model
    model = ArmModel.from_config(config.robot)
    normal = np.asarray(truth["wall"]["normal_base"], dtype=float)
    out = []
    for b in truth["buttons"]:
        pixel = b["pixel"]
        if pixel is None:
            continue
        u, v = pixel
        inside = (
            EDGE_MARGIN_PX <= u <= cam.width - EDGE_MARGIN_PX
            and EDGE_MARGIN_PX <= v <= cam.height - EDGE_MARGIN_PX
        )
        if not inside:
            continue
        # A button outside the workspace is a refusal, not a press trial.
        centre = np.asarray(b["center_base_m"], dtype=float)
        q_press = q
        reachable = True
        for offset in (config.task.standoff_m, 0.0):
            pose = solve_press_pose(
                model, q_press, centre + offset * normal, -normal, config.robot.joint_margin_rad
            )
            reachable = reachable and pose.reachable
            q_press = pose.q
        if reachable:
            out.append(int(b["id"]))
    return out


def _plate_in_view(config: Config, world: SimulatedWorld) -> bool:
    """The plate centre is in the image: the user sees the panel, not just a corner of it."""
    wall = world.truth()["wall"]
    pixel = world.project(np.asarray([wall["point_base_m"]], dtype=float))[0]
    cam = config.camera_model
    return pixel is not None and 0 <= pixel[0] < cam.width and 0 <= pixel[1] < cam.height


def trial_config(config: Config, seed: int, calibrate_finger: bool = True) -> Config:
    """The bench's config for one trial: the given seed on a lockstep clock; the camera sees
    the finger when the trial calibrates it (as the real camera always does)."""
    cfg = config.model_copy(deep=True)
    cfg.sim.seed = seed
    cfg.sim.clock = "lockstep"
    if calibrate_finger:
        load_simulator().draw_finger(cfg)
    return cfg


def run_trial(
    config: Config,
    seed: int,
    budget_s: float = BUDGET_S,
    start: StartKind = "random",
    calibrate_finger: bool = True,
) -> dict[str, Any]:
    """One trial in its own event loop; the per-trial record of the benchmark.

    With ``calibrate_finger`` the trial's arm (its own seeded build errors) first goes through
    ``wheelarm calibrate finger``, as an installed arm would.
    """
    started = time.perf_counter()
    try:
        record = asyncio.run(_trial(config, seed, budget_s, start, calibrate_finger))
    except StartPoseError as exc:
        record = _empty_record(seed, "setup", str(exc))
    except Exception as exc:
        # One broken trial is a failed trial with its reason, not a lost benchmark run.
        log.exception("trial with seed %d crashed", seed)
        record = _empty_record(seed, "error", f"{type(exc).__name__}: {exc}")
    record["wall_s"] = round(time.perf_counter() - started, 1)
    return record


def _empty_record(seed: int, outcome: str, reason: str) -> dict[str, Any]:
    return {
        "seed": seed,
        "target": None,
        "success": False,
        "outcome": outcome,
        "reason": reason,
        "time_s": None,
        "contact_error_mm": None,
        "peak_force_n": None,
        "wrong_buttons": [],
        "collisions": 0,
        "finger_correction_mm": None,
    }


@dataclass
class PreparedTrial:
    """A trial's arm before the touch: its calibrated config, start pose and buttons."""

    config: Config  # with the finger mount the calibration measured
    world: SimulatedWorld  # the trial's lockstep world, the arm at the start pose
    clock: LockstepClock
    start: StartPose
    targets: list[int]  # buttons in view there that the arm can press
    rng: np.random.Generator  # picks the target, as it did for the start pose
    correction_mm: list[float] | None

    @property
    def finger_xyz_m(self) -> tuple[float, ...]:
        return tuple(self.config.robot.mounts.finger.xyz)


async def prepare(
    config: Config, seed: int, start_kind: StartKind = "random", calibrate_finger: bool = True
) -> PreparedTrial:
    """The trial's world, its finger calibrated (``wheelarm calibrate finger``) and the arm
    at its start pose: the same for the lockstep and the real-time benchmark."""
    config = trial_config(config, seed, calibrate_finger)
    clock = LockstepClock()
    world = load_simulator().new_world(config, clock)
    correction_mm = None
    if calibrate_finger:
        config, correction_mm = await _calibrate_finger(config, clock, world)
    rng = np.random.default_rng(np.random.SeedSequence([seed & 0xFFFFFFFF, 0x7A5C]))
    start, targets = _place_arm(config, world, rng, start_kind)
    return PreparedTrial(config, world, clock, start, targets, rng, correction_mm)


def prepare_trial(config: Config, seed: int, calibrate_finger: bool = True) -> PreparedTrial:
    """``prepare`` in an event loop of its own (from synchronous code)."""
    return asyncio.run(prepare(config, seed, "random", calibrate_finger))


async def _trial(
    config: Config, seed: int, budget_s: float, start_kind: StartKind, calibrate_finger: bool
) -> dict[str, Any]:
    # The import pulls in the whole app; keep it out of the parent that only fans out trials.
    from wheelarm.app import App

    prepared = await prepare(config, seed, start_kind, calibrate_finger)
    config, clock, world = prepared.config, prepared.clock, prepared.world
    # The world recorded its first frame's pose at creation, before the arm was placed: let a
    # few frame periods pass so the camera's first frame is one taken from the start pose.
    await clock.advance(PLACED_FRAMES / load_simulator().setup(config).camera_fps)
    app = App(config, clock=clock, token="bench")
    # The drivers find this world: the app starts with the arm where the user left it, so the
    # map is built from that view (a teleport under a running tracker is no user's motion).
    load_simulator().attach(app.context.shared, world)
    await app.start()
    try:
        record = await _drive(app, prepared, seed, budget_s)
    finally:
        await app.stop()
    record["finger_correction_mm"] = prepared.correction_mm
    return record


async def _calibrate_finger(
    config: Config, clock: LockstepClock, world: SimulatedWorld
) -> tuple[Config, list[float]]:
    """``wheelarm calibrate finger`` on the trial's world; the config with the measured mount."""
    from wheelarm.finger_calibration import calibrate_lockstep

    shared: dict[str, Any] = {}
    load_simulator().attach(shared, world)
    out, calib = await calibrate_lockstep(config, clock, shared, STEP_S)
    # The vision masks no finger yet, and a button just above it would share its template
    # with the finger: the trial itself runs without the finger in the image.
    world.set_finger_visible(False)
    return out, [round(1000.0 * float(v), 2) for v in calib.correction_m]


def _place_arm(
    config: Config, world: SimulatedWorld, rng: np.random.Generator, kind: StartKind
) -> tuple[StartPose, list[int]]:
    """Put the arm at a start pose that shows the panel and a button it can press."""
    q_home = np.asarray(load_simulator().setup(config).home_joints_rad, dtype=float)
    truth = world.truth()
    if kind == "home":
        targets = visible_targets(config, truth, q_home)
        if not targets:
            raise StartPoseError("the home view shows no reachable button")
        return _describe_start(truth, q_home), targets
    for _ in range(20):
        start = choose_start(config, truth, q_home, rng)
        world.set_joints(start.q)
        if not _plate_in_view(config, world):
            continue
        truth_there = world.truth()
        targets = visible_targets(config, truth_there, start.q)
        if targets:
            # Reported as the true camera has it, like the home start.
            return _describe_start(truth_there, start.q), targets
    raise StartPoseError("no start pose shows a reachable button")


async def _drive(app: Any, prepared: PreparedTrial, seed: int, budget_s: float) -> dict[str, Any]:
    clock, world, config, start = prepared.clock, prepared.world, prepared.config, prepared.start
    targets, rng = prepared.targets, prepared.rng
    await clock.advance(SETTLE_S)
    truth = world.truth()
    # The touch is on the newest frame, as the phone shows it.
    targets = [i for i in targets if truth["buttons"][i]["pixel"] is not None]
    if not targets:
        raise StartPoseError("no button is in the first frames any more")
    target = int(rng.choice(targets))
    pixel = truth["buttons"][target]["pixel"]
    touched_s = clock.now()
    record = _empty_record(seed, "refused", "")
    record.update(
        target=target,
        touch_px=[round(float(pixel[0]), 1), round(float(pixel[1]), 1)],
        start_distance_m=round(start.distance_m, 3),
        start_tilt_deg=round(math.degrees(start.tilt_rad), 1),
    )
    try:
        await app.select_target(float(pixel[0]), float(pixel[1]), truth["frame_seq"])
    except TargetRejectedError as exc:
        record["reason"] = f"touch refused: {exc}"
        return record
    deadline = touched_s + budget_s
    timeline: Timeline = []
    while app.task is not None and clock.now() < deadline:
        await clock.advance(STEP_S)
        note_progress(timeline, clock.now() - touched_s, app.status())
    record["timeline"] = timeline
    timed_out = app.task is not None
    state_at_end = app.state
    record["vision_at_end"] = _vision_summary(app.status())
    if timed_out:
        app.stop_motion()
        await clock.advance(STEP_S)
    truth = world.truth()
    return _judge(
        record, config, truth, app.last_task, touched_s, timed_out, budget_s, state_at_end
    )


Timeline = list[tuple[float, str, str, int, int]]


def note_progress(timeline: Timeline, since_touch_s: float, status: dict[str, Any]) -> None:
    """Append (s since the touch, state, map quality, keyframes, scale samples) when one of
    the first three changed: where a slow trial spent its time."""
    entry = (
        round(since_touch_s, 1),
        str(status["state"]),
        str(status["map"]["quality"]),
        int(status["map"]["keyframes"]),
        int(status["scale"]["samples"]),
    )
    if not timeline or entry[1:4] != timeline[-1][1:4]:
        timeline.append(entry)


def _vision_summary(status: dict[str, Any]) -> dict[str, Any]:
    """What the vision had when the trial ended: the first thing to read about a failure."""
    return {
        "map": status["map"]["quality"],
        "keyframes": status["map"]["keyframes"],
        "scale_samples": status["scale"]["samples"],
        "scale_converged": status["scale"].get("converged"),
        "tracking": status["target"]["tracking"],
        # A stage that failed halts the arm, which the task then reports as a stop.
        "warning": status.get("warning"),
        "fault": status.get("fault"),
    }


def _judge(
    record: dict[str, Any],
    config: Config,
    truth: dict[str, Any],
    last: Any,
    touched_s: float,
    timed_out: bool,
    budget_s: float,
    state_at_end: str,
) -> dict[str, Any]:
    target = record["target"]
    presses = truth["presses"]
    hits = [p for p in presses if p["button"] == target and p["registered"]]
    others = [p for p in presses if not (p["button"] == target and p["registered"])]
    wrong = sorted({int(p["button"]) for p in others if p["button"] is not None})
    peak = float(truth["max_force_n"])
    reason: str | None
    if timed_out:
        outcome, reason = "timeout", f"still {state_at_end} after {budget_s:.0f} s"
    else:
        outcome = last.outcome if last is not None else "unknown"
        reason = last.reason if last is not None else None
    record.update(
        outcome=outcome,
        task_duration_s=None if last is None or timed_out else round(last.duration_s, 2),
        peak_force_n=round(peak, 3),
        wrong_buttons=wrong,
        collisions=len(truth["collisions"]),
    )
    if last is not None and last.surface_error_m is not None:
        record["surface_error_mm"] = round(1000.0 * last.surface_error_m, 3)
    if hits:
        record["time_s"] = round(float(hits[0]["time_s"]) - touched_s, 3)
        record["contact_error_mm"] = round(1000.0 * float(hits[0]["offset_m"]), 3)
    problems = []
    if not hits:
        problems.append("the button registered no press")
    if wrong:
        problems.append(f"pressed the wrong button(s) {wrong}")
    off_cap = [p for p in others if p["button"] is None]
    if off_cap:
        problems.append(f"pushed the plate {len(off_cap)} time(s) beside a button")
    if truth["collisions"]:
        problems.append("collision: " + "; ".join(str(c["detail"]) for c in truth["collisions"]))
    if peak >= config.task.max_force_n:
        problems.append(f"peak force {peak:.1f} N at or above {config.task.max_force_n:.1f} N")
    record["success"] = not problems
    if problems:
        record["reason"] = "; ".join(([reason] if reason else []) + problems)
    else:
        record["reason"] = reason
    return record


def _percentile(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None


def summarise(per_trial: list[dict[str, Any]]) -> dict[str, Any]:
    """The benchmark's JSON from the per-trial records (percentiles: numpy's linear method)."""
    n = len(per_trial)
    times = [t["time_s"] for t in per_trial if t["time_s"] is not None]
    errors = [t["contact_error_mm"] for t in per_trial if t["contact_error_mm"] is not None]
    forces = [t["peak_force_n"] for t in per_trial if t["peak_force_n"] is not None]
    surface = [
        abs(t["surface_error_mm"]) for t in per_trial if t.get("surface_error_mm") is not None
    ]
    wrong = sum(len(t["wrong_buttons"]) for t in per_trial)
    successes = sum(1 for t in per_trial if t["success"])
    return {
        "trials": n,
        "success_rate": round(successes / n, 4) if n else None,
        "time_s": {"p50": _percentile(times, 50), "p95": _percentile(times, 95)},
        "contact_error_mm": {
            "p50": _percentile(errors, 50),
            "p95": _percentile(errors, 95),
            "max": round(max(errors), 3) if errors else None,
        },
        "peak_force_n": {"max": round(max(forces), 3) if forces else None},
        # How far the first touch was from the surface the vision predicted, either way.
        "surface_error_mm": {
            "p50": _percentile(surface, 50),
            "p95": _percentile(surface, 95),
            "max": round(max(surface), 3) if surface else None,
        },
        "wrong_buttons": wrong,
        "per_trial": per_trial,
    }


def _progress(done: int, total: int, record: dict[str, Any]) -> None:
    verdict = "ok  " if record["success"] else "FAIL"
    detail = (
        f"seed {record['seed']} button {record['target']}: {record['outcome']}, "
        f"{record['time_s']} s, {record['contact_error_mm']} mm, {record['peak_force_n']} N"
    )
    reason = "" if record["success"] else f" — {record['reason']}"
    print(
        f"[{done}/{total}] {verdict} {detail} (wall {record['wall_s']} s){reason}",
        file=sys.stderr,
        flush=True,
    )


def exit_with_parent(parent_pid: int, poll_s: float = 1.0) -> None:
    """In a worker: end this process as soon as the bench that started it is gone.

    A SIGTERM or SIGKILL to the bench would otherwise leave its workers running trials for
    minutes with nobody to report to.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="parent watch", daemon=True).start()


def run_task_bench(
    config: Config,
    trials: int = 50,
    seed: int | None = None,
    budget_s: float = BUDGET_S,
    workers: int = MAX_WORKERS,
    start: StartKind = "random",
    calibrate_finger: bool = True,
) -> dict[str, Any]:
    """``trials`` independent seeded trials (seeds ``seed``, ``seed + 1``, …; default
    ``sim.seed``), at most ``workers`` in parallel processes; the benchmark's JSON object.

    ``budget_s`` is the simulated time a trial may take from the touch; ``start`` where the
    arm starts (``StartKind``).
    """
    if trials < 1:
        raise ValueError("trials must be at least 1")
    first = config.sim.seed if seed is None else seed
    seeds = [first + i for i in range(trials)]
    records: dict[int, dict[str, Any]] = {}
    print(f"task bench: {trials} trial(s), seeds {seeds[0]}–{seeds[-1]}", file=sys.stderr)
    if workers <= 1 or trials == 1:
        for s in seeds:
            records[s] = run_trial(config, s, budget_s, start, calibrate_finger)
            _progress(len(records), trials, records[s])
    else:
        # Fresh interpreters: a fork would copy the parent's threads' locks mid-state.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            min(workers, trials),
            mp_context=context,
            initializer=exit_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            futures: dict[Future[dict[str, Any]], int] = {
                pool.submit(run_trial, config, s, budget_s, start, calibrate_finger): s
                for s in seeds
            }
            for fut in as_completed(futures):
                s = futures[fut]
                records[s] = fut.result()
                _progress(len(records), trials, records[s])
    return summarise([records[s] for s in seeds])
