"""Press trials on the wall clock: ``wheelarm run`` in a CPU budget, the simulated world outside.

Each trial starts the simulator's world process on one core and the
app, as a user starts it, on another, held to ``cpu_budget`` of that core by a cgroup. The arm
is placed and its finger calibrated as in the lockstep benchmark (same seeds, same panels);
then the button is touched over the web API exactly as the GUI does, and the simulator's truth
judges the press.
"""

from __future__ import annotations

import json
import math
import os
import queue
import re
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

from wheelarm.app import TaskOutcome
from wheelarm.bench.cpu_budget import CpuBudget
from wheelarm.bench.load import Load
from wheelarm.bench.stream_client import StreamClient
from wheelarm.bench.task import (
    PreparedTrial,
    Timeline,
    _empty_record,
    _judge,
    _percentile,
    note_progress,
    prepare_trial,
    summarise,
)
from wheelarm.config import Config
from wheelarm.extensions import load_simulator

WORLD_CORE, APP_CORE = 0, 1  # the app's core is the one its budget is a fraction of
TOKEN = "realtime-bench"
START_LIMIT_S = 120.0  # wall time for a process to start and say it is ready
FRAME_LIMIT_S = 30.0  # ... and for the app's first frames with the button in them
SETTLE_S = 1.0  # after the first frame, before the touch (the sensors fill)
BUDGET_S = 90.0  # wall time from the touch before a trial counts as timed out
IDLE_S = 20.0  # how long ``app_cpu`` leaves the app alone before the touch (s)
POLL_S = 0.25  # the bench reads the status this often (a phone's GUI does about as much)
EXIT_LIMIT_S = 10.0
LOG_TAIL = 20  # lines of the app's log (requests left out) kept with a failed trial
SERVING = re.compile(r"wheelarm: serving on port (\d+)")
FINAL_STATES = ("done", "aborted", "stopped", "fault")


class ChildProcess:
    """A child process whose output lines are collected (and waited for)."""

    def __init__(
        self,
        cmd: list[str],
        preexec: Callable[[], None] | None = None,
        cwd: str | Path | None = None,
    ) -> None:
        self.proc = subprocess.Popen(
            cmd,
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            preexec_fn=preexec,
            # The token comes from the command line, never from the caller's environment.
            env={k: v for k, v in os.environ.items() if k != "WHEELARM_TOKEN"},
        )
        self.lines: list[str] = []
        self._new: queue.Queue[str | None] = queue.Queue()
        assert self.proc.stdout is not None
        threading.Thread(target=self._pump, args=(self.proc.stdout,), daemon=True).start()

    def _pump(self, stream: IO[str]) -> None:
        for line in stream:
            self.lines.append(line)
            self._new.put(line)
        self._new.put(None)

    def wait_for(self, pattern: re.Pattern[str], limit_s: float, what: str) -> re.Match[str]:
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            try:
                line = self._new.get(timeout=0.5)
            except queue.Empty:
                continue
            if line is None:
                break
            found = pattern.search(line)
            if found:
                return found
        raise RuntimeError(f"{what} did not start: {''.join(self.lines[-15:]).strip()}")

    def cpu_s(self) -> float:
        """User + system CPU time of the process, all its threads (s)."""
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(EXIT_LIMIT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class ApiClient:
    """The app's web API with a pairing token: (HTTP status, JSON body) per request."""

    def __init__(self, port: int, token: str = TOKEN, timeout_s: float = 30.0) -> None:
        self.base = f"http://127.0.0.1:{port}"
        self.token = token
        self.timeout_s = timeout_s

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        req = urllib.request.Request(
            self.base + path,
            data=None if body is None else json.dumps(body).encode(),
            method=method,
            headers={"Authorization": f"Bearer {self.token}", "Content-Type": "application/json"},
        )
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                return resp.status, json.loads(resp.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read() or b"null")

    def get(self, path: str) -> Any:
        status, body = self.call("GET", path)
        if status != 200:
            raise RuntimeError(f"GET {path}: {status} {body}")
        return body


def _sets(overrides: Sequence[str]) -> list[str]:
    return [arg for item in overrides for arg in ("--set", item)]


@contextmanager
def served_app(
    config_path: str,
    overrides: Sequence[str],
    seed: int,
    prepared: PreparedTrial,
    budget: CpuBudget | None,
    world_in_app: bool = False,
) -> Iterator[tuple[ApiClient, ChildProcess, str | None]]:
    """The world in a process of its own, the arm at the prepared start, and ``wheelarm run``
    (held to ``budget``) on it; both stopped on the way out. Also yields the world's address,
    for a benchmark that reads the truth faster than the web API serves it. With
    ``world_in_app`` the app runs the world itself, as a plain ``wheelarm run`` does (the
    budget then holds both; no address)."""
    with tempfile.TemporaryDirectory(prefix="wheelarm-world-") as tmp:
        address = str(Path(tmp) / "world.sock")
        common = [*overrides, f"sim.seed={seed}", "sim.clock=realtime"]
        simulator = load_simulator()
        world: ChildProcess | None = None
        app: ChildProcess | None = None
        try:
            if world_in_app:
                start = [round(float(v), 6) for v in prepared.start.q]
                # Placed after the scene is laid out, as the world process's arm is: a world
                # laid out in front of the start pose would be another scene.
                placed = [f"sim.place_joints_rad={start}"]
            else:
                world = ChildProcess(
                    simulator.world_process_argv(address, config_path, _sets(common)),
                    preexec=(lambda: os.sched_setaffinity(0, {WORLD_CORE})) if budget else None,
                )
                ready = re.compile(re.escape(simulator.ready_line))
                world.wait_for(ready, START_LIMIT_S, "the world")
                _place(address, prepared.start.q)
                placed = [f"sim.world={address}"]
            finger = [round(float(v), 6) for v in prepared.finger_xyz_m]
            # The trial has measured its finger (or chose not to) already. A world inside the
            # app is built from the app's config, so a measured mount there would move the true
            # finger too: that app measures its own at start, as a plain `wheelarm run` does.
            measured = (
                []
                if world_in_app
                else [f"robot.mounts.finger.xyz={finger}", "sim.calibrate_finger=false"]
            )
            app = ChildProcess(
                [
                    sys.executable,
                    "-m",
                    "wheelarm.cli",
                    "run",
                    "--config",
                    config_path,
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    *_sets(
                        [
                            *common,
                            *placed,
                            f"web.token={TOKEN}",
                            *measured,
                        ]
                    ),
                ],
                preexec=budget.enter if budget else None,
            )
            port = int(app.wait_for(SERVING, START_LIMIT_S, "wheelarm run").group(1))
            yield ApiClient(port), app, None if world_in_app else address
        finally:
            if app is not None:
                app.stop()
            if world is not None:
                world.stop()


def realtime_trial(
    config: Config,
    config_path: str,
    overrides: Sequence[str],
    seed: int,
    cpu_budget: float | None,
    calibrate_finger: bool = True,
    idle_s: float = 0.0,
    watch: bool = False,
    loaded: bool = False,
    world_in_app: bool = False,
) -> dict[str, Any]:
    """One trial on the wall clock; the per-trial record (the lockstep one plus timing).

    With ``idle_s`` the app is first left alone that long (no target, no request) and its CPU
    use then is the record's ``idle_cpu`` (cores). With ``watch`` a phone watches the video
    all along, as a user does (``stream_kb``: what it received). With ``loaded`` the press
    runs beside 50 status pollers, 10 video watchers and a spinning process per core (``load``:
    what they got). ``world_in_app``: see ``served_app``.
    """
    started = time.perf_counter()
    prepared = prepare_trial(config, seed, calibrate_finger)
    budget = None
    if cpu_budget is not None:
        budget = CpuBudget.create(cpu_budget, APP_CORE, f"wheelarm-bench-{os.getpid()}")
    try:
        served = served_app(config_path, overrides, seed, prepared, budget, world_in_app)
        with served as (api, app, _):
            watcher = StreamClient(api.base, TOKEN) if watch else None
            load = Load.heavy(api.base, TOKEN) if loaded else Load(api.base, TOKEN, 0, 0, 0)
            try:
                with load:
                    record = _drive(api, app, budget, config, seed, prepared, idle_s)
            finally:
                if watcher is not None:
                    watcher.close()
            if watcher is not None:
                record["stream_kb"] = round(watcher.bytes_read / 1024)
            if loaded:
                record["load"] = load.summary()
            if not record["success"]:
                # What the app logged is the first thing to read about a failed trial.
                lines = [line.rstrip() for line in app.lines if "aiohttp.access" not in line]
                record["log_tail"] = lines[-LOG_TAIL:]
    finally:
        if budget is not None:
            budget.remove()
    record["finger_correction_mm"] = prepared.correction_mm
    record["wall_s"] = round(time.perf_counter() - started, 1)
    return record


def _place(address: str, q: np.ndarray) -> None:
    """The arm where the trial starts, before the app sees it (as the user left it)."""
    world = load_simulator().connect(address)
    try:
        world.set_joints(q)
    finally:
        world.close()


def first_view(
    api: ApiClient, targets: list[int], limit_s: float = FRAME_LIMIT_S
) -> tuple[dict[str, Any], list[int]]:
    """The truth once the app shows frames with at least one of ``targets`` in them, and
    which of them."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        truth = api.get("/api/sim/truth")
        status = api.get("/api/status")
        visible = [i for i in targets if truth["buttons"][i]["pixel"] is not None]
        if status["frame_seq"] is not None and status["powered"] and visible:
            return truth, visible
        time.sleep(POLL_S)
    raise RuntimeError(f"no frame with the button in view within {limit_s:.0f} s")


def _drive(
    api: ApiClient,
    app: ChildProcess,
    budget: CpuBudget | None,
    config: Config,
    seed: int,
    prepared: PreparedTrial,
    idle_s: float,
) -> dict[str, Any]:
    first_view(api, prepared.targets)
    time.sleep(SETTLE_S)
    idle_cpu = None
    if idle_s > 0:
        cpu0_s = app.cpu_s()
        time.sleep(idle_s)
        idle_cpu = round((app.cpu_s() - cpu0_s) / idle_s, 3)
    truth, visible = first_view(api, prepared.targets)
    target = int(prepared.rng.choice(visible))
    pixel = truth["buttons"][target]["pixel"]
    record = _empty_record(seed, "refused", "")
    record.update(
        idle_cpu=idle_cpu,
        target=target,
        touch_px=[round(float(pixel[0]), 1), round(float(pixel[1]), 1)],
        start_distance_m=round(prepared.start.distance_m, 3),
        start_tilt_deg=round(math.degrees(prepared.start.tilt_rad), 1),
    )
    cpu0_s, throttled0 = app.cpu_s(), budget.throttled_periods() if budget else 0
    touched_s = time.monotonic()
    code, body = api.call(
        "POST", "/api/target", {"x": pixel[0], "y": pixel[1], "frame_seq": truth["frame_seq"]}
    )
    if code != 202:
        record["reason"] = f"touch refused: {body}"
        return record
    fps: list[float] = []
    latency: list[float] = []
    rate: list[float] = []
    timeline: Timeline = []
    status = api.get("/api/status")
    while time.monotonic() - touched_s < BUDGET_S:
        time.sleep(POLL_S)
        status = api.get("/api/status")
        note_progress(timeline, time.monotonic() - touched_s, status)
        vision, motion = status.get("vision") or {}, status.get("motion") or {}
        if vision.get("fps") is not None:
            fps.append(float(vision["fps"]))
        if vision.get("latency_s") is not None:
            latency.append(float(vision["latency_s"]))
        if motion.get("rate_hz") is not None and math.isfinite(motion["rate_hz"]):
            rate.append(float(motion["rate_hz"]))
        if _ended(status):
            break
    elapsed_s = time.monotonic() - touched_s
    timed_out = not _ended(status)
    if timed_out:
        api.call("POST", "/api/stop", {})
    truth = api.get("/api/sim/truth")
    motion = status.get("motion") or {}
    record["scale_at_end"] = status.get("scale")
    record["map_at_end"] = status.get("map")
    record["timeline"] = timeline
    record.update(
        vision_fps=_percentile(fps, 50),
        vision_latency_s=_percentile(latency, 95),
        control_rate_hz=round(float(np.mean(rate)), 2) if rate else None,
        overruns=motion.get("overruns"),
        watchdog_trips=truth.get("watchdog_trips"),
        app_cpu=round((app.cpu_s() - cpu0_s) / elapsed_s, 3),
        throttled_periods=(budget.throttled_periods() - throttled0) if budget else None,
    )
    last = TaskOutcome.from_status(status["last_task"]) if status["last_task"] else None
    state = str(status["state"])
    return _judge(record, config, truth, last, touched_s, timed_out, BUDGET_S, state)


def _ended(status: dict[str, Any]) -> bool:
    return status["last_task"] is not None and status["state"] in FINAL_STATES


def run_realtime_bench(
    config: Config,
    config_path: str,
    overrides: Sequence[str],
    trials: int,
    cpu_budget: float | None,
    seed: int | None = None,
    calibrate_finger: bool = True,
    watch: bool = False,
    loaded: bool = False,
    world_in_app: bool = False,
) -> dict[str, Any]:
    """``trials`` wall-clock trials one after another; the benchmark's JSON object."""
    if trials < 1:
        raise ValueError("trials must be at least 1")
    first = config.sim.seed if seed is None else seed
    budget = "no CPU budget" if cpu_budget is None else f"{cpu_budget:g} of one core"
    where = ", the world inside the app" if world_in_app else ""
    under = ", under load" if loaded else ""
    print(f"task bench (real time, {budget}{where}{under}): {trials} trial(s)", file=sys.stderr)
    records = []
    for i in range(trials):
        try:
            record = realtime_trial(
                config,
                config_path,
                overrides,
                first + i,
                cpu_budget,
                calibrate_finger,
                watch=watch,
                loaded=loaded,
                world_in_app=world_in_app,
            )
        except Exception as exc:
            record = _empty_record(first + i, "error", f"{type(exc).__name__}: {exc}")
        records.append(record)
        print(_line(i + 1, trials, record), file=sys.stderr, flush=True)
    result = summarise(records)
    per_trial = result.pop("per_trial")
    rates = [r["control_rate_hz"] for r in records if r.get("control_rate_hz") is not None]
    result.update(
        cpu_budget=cpu_budget,
        watched=watch,
        loaded=loaded,
        world_in_app=world_in_app,
        vision_fps=_percentile([r["vision_fps"] for r in records if r.get("vision_fps")], 50),
        vision_latency_s=_percentile(
            [r["vision_latency_s"] for r in records if r.get("vision_latency_s")], 95
        ),
        control_rate_hz={
            "mean": round(float(np.mean(rates)), 2) if rates else None,
            "min": round(min(rates), 2) if rates else None,
        },
        stalls={
            "watchdog_trips": sum(r.get("watchdog_trips") or 0 for r in records),
            "overruns": sum(r.get("overruns") or 0 for r in records),
            "throttled_periods": sum(r.get("throttled_periods") or 0 for r in records),
        },
        app_cpu=_percentile([r["app_cpu"] for r in records if r.get("app_cpu")], 50),
        per_trial=per_trial,
    )
    return result


def app_cpu(config: Config, config_path: str, overrides: Sequence[str]) -> dict[str, Any]:
    """The whole app's CPU (all threads, the simulated world excluded), idle and tracking."""
    record = realtime_trial(config, config_path, overrides, config.sim.seed, None, idle_s=IDLE_S)
    return {
        "idle_cpu": record["idle_cpu"],
        # From the touch to the task's end the vision tracks the button in every frame.
        "tracking_cpu_per_video_s": record.get("app_cpu"),
        "camera_fps": load_simulator().setup(config).camera_fps,
        "vision_fps": record.get("vision_fps"),
        "trial": {k: record.get(k) for k in ("seed", "outcome", "time_s", "reason")},
    }


def _line(done: int, total: int, record: dict[str, Any]) -> str:
    verdict = "ok  " if record["success"] else "FAIL"
    return (
        f"[{done}/{total}] {verdict} seed {record['seed']}: {record['outcome']}, "
        f"{record.get('time_s')} s, {record.get('contact_error_mm')} mm, "
        f"{record.get('peak_force_n')} N, vision {record.get('vision_fps')} frames/s, "
        f"control {record.get('control_rate_hz')} Hz, app {record.get('app_cpu')} core"
        + ("" if record["success"] else f" — {record['reason']}")
    )
