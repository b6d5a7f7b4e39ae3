"""Vision pipeline speed on one core: per-stage latency, fps, the paper's full-frame baseline."""

from __future__ import annotations

import asyncio
import math
import os
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, TypeVar

import cv2
import numpy as np

from wheelarm.bench.accuracy import camera_ik, camera_task
from wheelarm.bench.sim_drivers import start_sim_rig
from wheelarm.clock import LockstepClock
from wheelarm.config import Config
from wheelarm.drivers import DriverContext, Frame, JointState, RangeReading
from wheelarm.kinematics import ArmModel
from wheelarm.topics import Topic
from wheelarm.vision.pipeline import VisionPipeline
from wheelarm.vision.sift_tracker import SiftTracker, to_gray

T = TypeVar("T")

# Stage bodies of VisionPipeline, by the name the timing clock sees.
PER_FRAME = {
    "sift_step": "sift",
    "ptam_step": "ptam",
    "footprint_step": "footprint",
    "target_step": "target",
}
OTHER = {"echo_step": "scale", "redetect_step": "redetect"}
DISTANCE_M = 0.35
SWEEP_S = 3.0
APPROACH_S = 2.0
APPROACH_M = 0.12
CONTROL_HZ = 50.0


@dataclass
class Recording:
    """Frames, joint states and sonar readings of one simulated run, replayable."""

    frames: list[Frame] = field(default_factory=list)
    joints: list[JointState] = field(default_factory=list)
    ranges: list[RangeReading] = field(default_factory=list)
    touch_px: tuple[float, float] = (0.0, 0.0)


class TimingClock(LockstepClock):
    """Lockstep clock whose blocking jobs run one at a time and are timed by function name.

    One job at a time is what one core gives: the stage timings add up to the frame's cost.
    With ``stage_cpu`` every job runs on that CPU. ``cpu_*`` hold the same for the CPU time of
    the job's thread, which other processes on the machine do not inflate.
    """

    def __init__(self, stage_cpu: int | None = None) -> None:
        super().__init__()
        self._stage_cpu = stage_cpu
        self.timings: dict[str, list[float]] = defaultdict(list)
        self.by_frame: dict[str, list[tuple[int, float]]] = defaultdict(list)
        self.cpu_timings: dict[str, list[float]] = defaultdict(list)
        self.cpu_by_frame: dict[str, list[tuple[int, float]]] = defaultdict(list)
        self._one_core = threading.Lock()

    async def run_blocking(self, fn: Callable[..., T], *args: object) -> T:
        name = getattr(fn, "__name__", type(fn).__name__)
        # Stage bodies take their frame (or the frame's SIFT result) first: its seq.
        seq = getattr(args[0], "seq", None) if args else None

        def timed() -> T:
            with self._one_core:
                if self._stage_cpu is not None:
                    os.sched_setaffinity(0, {self._stage_cpu})  # this thread only (Linux)
                start, start_cpu = time.perf_counter(), time.thread_time()
                try:
                    return fn(*args)
                finally:
                    elapsed = time.perf_counter() - start
                    cpu = time.thread_time() - start_cpu
                    self.timings[name].append(elapsed)
                    self.cpu_timings[name].append(cpu)
                    if isinstance(seq, int):
                        self.by_frame[name].append((seq, elapsed))
                        self.cpu_by_frame[name].append((seq, cpu))

        return await self.run_in_thread(timed)


@dataclass(frozen=True)
class Cores:
    """Where the benchmark runs: the vision stages on ``stage``, the rest on ``other``."""

    stage: int | None
    other: int | None


@contextmanager
def one_core() -> Iterator[Cores]:
    """OpenCV on one thread; the vision stages get one CPU of their own and everything else
    (the event loop, the mapper's pool) another, as PTAM's tracking and mapping threads do on
    a 2-core machine (restored afterwards). With one CPU both share it.

    The process is pinned to the other CPU, so threads started inside inherit it; stage jobs
    move their thread to the stage CPU (`TimingClock`).
    """
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    previous: set[int] | None = None
    cores = Cores(None, None)
    if hasattr(os, "sched_getaffinity"):
        previous = os.sched_getaffinity(0)
        ordered = sorted(previous)
        other = ordered[1] if len(ordered) > 1 else ordered[0]
        cores = Cores(stage=ordered[0], other=other)
        os.sched_setaffinity(0, {other})
    try:
        yield cores
    finally:
        cv2.setNumThreads(threads)
        if previous is not None:
            os.sched_setaffinity(0, previous)


def percentiles_ms(samples: list[float]) -> dict[str, float | None]:
    if not samples:
        return {"p50_ms": None, "p95_ms": None, "p99_ms": None, "n": 0}
    ms = np.asarray(samples) * 1000.0
    p50, p95, p99 = np.percentile(ms, [50, 95, 99])
    return {"p50_ms": float(p50), "p95_ms": float(p95), "p99_ms": float(p99), "n": int(ms.size)}


def run_pipeline_bench(config: Config, frames: int = 0, rounds: int = 3) -> dict[str, Any]:
    """Record a touch, sweep and approach in the simulator, then replay it through the vision
    stages on one core, timing each stage, and time the paper's literal method on the same
    frames. ``frames`` (0 = all) limits the replay.

    ``baseline_fps`` is the paper's method: the same stages with full-frame SIFT + FLANN every
    frame in place of the windowed tracker; ``baseline_sift_only_fps`` that tracker alone.

    Both are timed ``rounds`` times, back to back in each round, and each is reported from its
    fastest round, as timeit does: other load on the machine only ever slows a round (the
    baseline's memory-bound full-frame SIFT by up to a third here). The stages' figures are
    their fastest round's (CPU time), ``baseline_*`` the baseline's fastest round's, ``speedup``
    the ratio of the two; every round's figures are in ``rounds``.
    """
    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, not {rounds}")
    recording = asyncio.run(record(config))
    if frames:
        recording.frames = recording.frames[:frames]
    results = []
    with one_core() as cores:
        for _ in range(rounds):
            result = asyncio.run(replay(config, recording, stage_cpu=cores.stage))
            full_frame = _full_frame_times(config, recording, cores.stage)
            result["cpu"] = cores.stage
            result["other_cpu"] = cores.other
            results.append(_with_baseline(result, *full_frame))
    return fastest_rounds(results)


def fastest_rounds(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The stages' fastest round (CPU time) with the baseline's fastest round's figures and the
    speedup of the one over the other; every round's figures in ``rounds``."""
    summaries = [_round_summary(r) for r in results]
    chosen = max(results, key=lambda r: r["cpu_time"]["fps"] or 0.0)
    fastest = max(results, key=lambda r: r["baseline_fps"] or 0.0)
    for key in ("baseline_fps", "baseline_sift_only_fps", "baseline_sift"):
        if key in fastest:
            chosen[key] = fastest[key]
    cpu_fastest = max(results, key=lambda r: r["cpu_time"]["baseline_fps"] or 0.0)
    chosen["cpu_time"]["baseline_fps"] = cpu_fastest["cpu_time"]["baseline_fps"]
    _add_speedup(chosen, chosen["cpu_time"])
    chosen["rounds"] = summaries
    return chosen


def _with_baseline(
    result: dict[str, Any], full_frame_s: list[float], full_frame_cpu_s: list[float]
) -> dict[str, Any]:
    """A replay's result with the baseline's fps and the speedup over it added."""
    others_s = result.pop("other_stages_s")
    cpu_result = result["cpu_time"]
    cpu_others_s = cpu_result.pop("other_stages_s")
    result["baseline_fps"] = result["baseline_sift_only_fps"] = None
    cpu_result["baseline_fps"] = None
    if full_frame_s:
        mean_full_s = float(np.mean(full_frame_s))
        result["baseline_fps"] = 1.0 / (mean_full_s + others_s)
        result["baseline_sift_only_fps"] = 1.0 / mean_full_s
        result["baseline_sift"] = percentiles_ms(full_frame_s)
        cpu_result["baseline_fps"] = 1.0 / (float(np.mean(full_frame_cpu_s)) + cpu_others_s)
    _add_speedup(result, cpu_result)
    return result


def _add_speedup(*blocks: dict[str, Any]) -> None:
    for block in blocks:
        fps, base = block["fps"], block["baseline_fps"]
        block["speedup"] = fps / base if fps and base else None


def _round_summary(result: dict[str, Any]) -> dict[str, Any]:
    cpu = result["cpu_time"]
    return {
        "fps": result["fps"],
        "baseline_fps": result["baseline_fps"],
        "speedup": result["speedup"],
        "cpu_fps": cpu["fps"],
        "cpu_baseline_fps": cpu["baseline_fps"],
        "cpu_speedup": cpu["speedup"],
        "cpu_p99_ms": cpu["total"]["p99_ms"],
    }


async def record(config: Config) -> Recording:
    """Camera 35 cm from a button: touch it, sweep sideways (initialisation, scale), approach."""
    clock = LockstepClock()
    sim = await start_sim_rig(DriverContext(clock=clock, config=config))
    camera, sonar, arm, world = sim.camera, sim.sonar, sim.arm, sim.world
    model = ArmModel.from_config(config.robot)
    truth = world.truth()
    normal = np.asarray(truth["wall"]["normal_base"], dtype=float)
    button = truth["buttons"][0]
    centre = np.asarray(button["center_base_m"], dtype=float)
    side = np.cross(normal, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    start = centre + normal * DISTANCE_M
    q = camera_ik(model, world.joint_state()[0], start, -normal)
    if q is None:
        raise RuntimeError("the benchmark pose is out of reach for this arm")
    world.set_joints(q)
    rec = Recording()
    t0 = math.inf  # the path starts once the arm has settled at the start pose

    def path(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if t_s < 0:
            return start, np.zeros(3)
        if t_s < SWEEP_S:
            w = 2 * math.pi / SWEEP_S
            s = 0.1 * DISTANCE_M * math.sin(w * t_s)
            return start + side * s, side * 0.1 * DISTANCE_M * w * math.cos(w * t_s)
        u = min((t_s - SWEEP_S) / APPROACH_S, 1.0)
        speed = APPROACH_M / APPROACH_S if u < 1.0 else 0.0
        return start - normal * APPROACH_M * u, -normal * speed

    async def grab() -> None:
        seq = -1
        while True:
            frame = await camera.next_frame(seq)
            seq = frame.seq
            rec.frames.append(frame)

    async def ping() -> None:
        while True:
            rec.ranges.append(await sonar.read())

    async def servo() -> None:
        t_next = clock.now()
        while True:
            state = await arm.read_state()
            rec.joints.append(state)
            position, velocity = path(clock.now() - t0)
            task, err = camera_task(model, state.positions_rad, position, -normal)
            want = np.concatenate([velocity + 8.0 * err[:3], 8.0 * err[3:]])
            qdot = task.T @ np.linalg.solve(task @ task.T + 1e-5 * np.eye(5), want)
            await arm.command_velocity(np.clip(qdot, -model.max_speed, model.max_speed))
            t_next += 1.0 / CONTROL_HZ
            await clock.sleep_until(t_next)

    tasks = [asyncio.create_task(c) for c in (grab(), ping(), servo())]
    try:
        await clock.advance(0.2)
        # Frames rendered before the teleport settled are not part of the run.
        rec.frames.clear()
        rec.ranges.clear()
        rec.joints.clear()
        await clock.advance(0.1)
        t0 = clock.now()
        pixel = world.truth()["buttons"][0]["pixel"]
        if pixel is None:
            raise RuntimeError("the benchmark button is not in view")
        rec.touch_px = (float(pixel[0]), float(pixel[1]))
        await clock.advance(SWEEP_S + APPROACH_S + 0.3)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for driver in (arm, sonar, camera):
            await driver.stop()
    return rec


async def replay(
    config: Config, rec: Recording, paced: bool = True, stage_cpu: int | None = None
) -> dict[str, Any]:
    """Feed the recording through a VisionPipeline in lockstep, timing every stage body.

    ``paced``: frames are published no faster than the camera took them (wall clock), as a
    camera delivers them, so the mapper gets the time between frames it would get on the
    robot; a frame whose stages take longer only delays the next one (none is dropped).
    """
    clock = TimingClock(stage_cpu)
    frames: Topic[Frame] = Topic("frames")
    ranges: Topic[RangeReading] = Topic("ranges")
    joints: Topic[JointState] = Topic("joints")
    # The mapper in a thread of its own, as in the app: its bundle adjustment runs beside the
    # stages, on the other core, as PTAM splits tracking and mapping.
    mapper = ThreadPoolExecutor(1, thread_name_prefix="mapper")
    pipeline = VisionPipeline(config, clock, frames, ranges, joints, executor=mapper)
    events: list[tuple[float, int, Any]] = []
    events += [(j.stamp_s, 0, j) for j in rec.joints]
    events += [(r.stamp_s, 1, r) for r in rec.ranges]
    events += [(f.stamp_s, 2, f) for f in rec.frames]
    events.sort(key=lambda e: (e[0], e[1]))
    first_frame = rec.frames[0]
    touched = False
    task = asyncio.create_task(pipeline.run())
    wall_start = time.perf_counter()
    try:
        await clock.run_until(events[0][0])
        for stamp_s, kind, item in events:
            await clock.run_until(stamp_s)
            if kind == 0:
                joints.publish(item)
            elif kind == 1:
                ranges.publish(item)
            else:
                due_s = wall_start + (stamp_s - first_frame.stamp_s)
                if paced and time.perf_counter() < due_s:
                    await asyncio.sleep(due_s - time.perf_counter())
                frames.publish(item)
                if not touched and item.seq > first_frame.seq:
                    await pipeline.select(rec.touch_px, first_frame.seq)
                    touched = True
        await clock.advance(0.2)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await pipeline.close()
        mapper.shutdown(wait=True)
    wall_s = time.perf_counter() - wall_start
    timings = clock.timings
    stages, per_frame = _stage_stats(timings, clock.by_frame)
    busy_s = sum(sum(v) for v in timings.values())
    frames_done = len(timings.get("ptam_step", []))
    cpu_stages, cpu_per_frame = _stage_stats(clock.cpu_timings, clock.cpu_by_frame)
    cpu_busy_s = sum(sum(v) for v in clock.cpu_timings.values())
    cpu_sift_s = sum(clock.cpu_timings.get("sift_step", [])) + sum(
        clock.cpu_timings.get("redetect_step", [])
    )
    sift_s = sum(timings.get("sift_step", [])) + sum(timings.get("redetect_step", []))
    status = pipeline.status()
    return {
        "frames": frames_done,
        "fps": frames_done / busy_s if busy_s > 0 else None,
        "total": percentiles_ms(list(per_frame.values())),
        "stages": stages,
        # The same from thread CPU time: what the stages cost without the machine's other load.
        "cpu_time": {
            "fps": frames_done / cpu_busy_s if cpu_busy_s > 0 else None,
            "total": percentiles_ms(list(cpu_per_frame.values())),
            "stages": cpu_stages,
            "other_stages_s": (cpu_busy_s - cpu_sift_s) / frames_done if frames_done else 0.0,
        },
        "wall_s": wall_s,
        "map": status["map"],
        "scale": status["scale"],
        "tracked_frames": pipeline.stats.frames_tracked,
        "half_resolution_frames": pipeline.stats.frames_half_resolution,
        "lost_frames": pipeline.stats.frames_lost,
        "scale_verdicts": dict(pipeline.stats.scale_verdicts),
        "other_stages_s": (busy_s - sift_s) / frames_done if frames_done else 0.0,
    }


def _stage_stats(
    timings: dict[str, list[float]], by_frame: dict[str, list[tuple[int, float]]]
) -> tuple[dict[str, dict[str, float | None]], dict[int, float]]:
    """Percentiles per stage and the per-frame sums of the per-frame stages."""
    stages = {label: percentiles_ms(timings.get(name, [])) for name, label in PER_FRAME.items()}
    stages.update({label: percentiles_ms(timings.get(name, [])) for name, label in OTHER.items()})
    per_frame: dict[int, float] = defaultdict(float)
    for name in PER_FRAME:
        for seq, seconds in by_frame.get(name, []):
            per_frame[seq] += seconds
    return stages, per_frame


def full_frame_times(config: Config, rec: Recording) -> list[float]:
    """Seconds per frame (wall clock) of the paper's literal tracker: see _full_frame_times."""
    return _full_frame_times(config, rec)[0]


def _full_frame_times(
    config: Config, rec: Recording, stage_cpu: int | None = None
) -> tuple[list[float], list[float]]:
    """Seconds per frame of the paper's literal tracker: SIFT over the whole frame and FLANN
    against the template, every frame, on the same frames (wall clock, thread CPU time).

    The paper's tracker works at full resolution: neither the template nor the frame is
    resampled, whatever ``vision.sift_max_side_px`` and ``vision.redetect_scale`` say for the
    windowed tracker and its re-detection.
    """
    height, width = rec.frames[0].image.shape[:2]
    native = config.vision.model_copy(
        update={"sift_max_side_px": max(width, height), "redetect_scale": 1.0}
    )
    tracker = SiftTracker(native)
    try:
        tracker.select(to_gray(rec.frames[0].image), rec.touch_px)
    except ValueError:
        return [], []
    times, cpu_times = [], []
    # On the stages' CPU, in a thread of its own (pinning the caller would outlive the bench).
    with ThreadPoolExecutor(1) as pool:
        if stage_cpu is not None:
            pool.submit(os.sched_setaffinity, 0, {stage_cpu}).result()
        for frame in rec.frames[1:]:
            gray = to_gray(frame.image)
            elapsed, cpu = pool.submit(_timed, tracker.redetect, gray).result()
            times.append(elapsed)
            cpu_times.append(cpu)
    return times, cpu_times


def _timed(fn: Callable[..., Any], *args: object) -> tuple[float, float]:
    """(wall, thread CPU) seconds of one call."""
    start, start_cpu = time.perf_counter(), time.thread_time()
    fn(*args)
    return time.perf_counter() - start, time.thread_time() - start_cpu
