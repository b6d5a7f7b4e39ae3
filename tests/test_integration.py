"""Whole app: ``wheelarm run`` on the simulator, one touch over HTTP, the press in the truth log."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from wheelarm.bench.realtime import SERVING, ApiClient, ChildProcess
from wheelarm.config import load_config

REPO = Path(__file__).resolve().parents[1]
CAMERA = load_config(REPO / "config.yaml").camera_model
TOKEN = "integration-test-token"
START_LIMIT_S = 120.0  # wall time for the app to import, start its drivers and listen
FIRST_FRAME_LIMIT_S = 60.0  # wall time until the simulator has rendered a frame with buttons
# Wall time for the whole press. Simulated time runs as fast as the CPU allows (lockstep), so
# this bounds a hang, not the speed: a press is ~15 s simulated, minutes of CPU on a busy host.
TASK_LIMIT_S = 1500.0
EXIT_LIMIT_S = 2.0  # SIGTERM to process exit
EDGE_MARGIN_PX = 64.0
SEED = 11  # a panel the press task handles from the home view (bench task, start=home)
FINAL_STATES = ("done", "aborted", "stopped", "fault")


class RunningApp:
    """``wheelarm run --port 0`` on 127.0.0.1 with the simulator; its output is collected."""

    def __init__(self, overrides: list[str]) -> None:
        cmd = [sys.executable, "-m", "wheelarm.cli", "run", "--host", "127.0.0.1", "--port", "0"]
        for item in [f"web.token={TOKEN}", *overrides]:
            cmd += ["--set", item]
        child = ChildProcess(cmd, cwd=REPO)
        self.proc = child.proc
        self.lines = child.lines
        try:
            self.port = int(child.wait_for(SERVING, START_LIMIT_S, "wheelarm run").group(1))
        except RuntimeError as exc:
            self.kill()
            pytest.fail(f"wheelarm run did not report its port: {exc}")

    def tail(self, n: int = 40) -> str:
        return "".join(self.lines[-n:])

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        """(HTTP status, JSON body) of one request with the bearer token."""
        return ApiClient(self.port, TOKEN).call(method, path, body)

    def get(self, path: str) -> Any:
        status, body = self.call("GET", path)
        assert status == 200, f"GET {path}: {status} {body}"
        return body

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def running_app() -> Iterator[RunningApp]:
    # Lockstep: the app drives its own simulated clock as fast as the CPU allows, so the run
    # does not depend on how busy the machine is.
    app = RunningApp(["sim.clock=lockstep", f"sim.seed={SEED}"])
    try:
        yield app
    finally:
        app.kill()


def _visible_button(app: RunningApp) -> tuple[dict[str, Any], int]:
    """The button nearest the image centre in the newest rendered frame, and that frame."""
    deadline = time.monotonic() + FIRST_FRAME_LIMIT_S
    while time.monotonic() < deadline:
        truth = app.get("/api/sim/truth")
        status = app.get("/api/status")
        width, height = CAMERA.width, CAMERA.height
        visible = [
            b
            for b in truth["buttons"]
            if b["pixel"] is not None
            and EDGE_MARGIN_PX <= b["pixel"][0] <= width - EDGE_MARGIN_PX
            and EDGE_MARGIN_PX <= b["pixel"][1] <= height - EDGE_MARGIN_PX
        ]
        if truth["frame_seq"] is not None and visible and status["powered"]:
            best = min(
                visible,
                key=lambda b: abs(b["pixel"][0] - width / 2) + abs(b["pixel"][1] - height / 2),
            )
            return best, int(truth["frame_seq"])
        time.sleep(0.5)
    pytest.fail(f"no frame with a visible button within {FIRST_FRAME_LIMIT_S:.0f} s")


def _wait_for_task_end(app: RunningApp) -> dict[str, Any]:
    deadline = time.monotonic() + TASK_LIMIT_S
    states: list[str] = []
    while time.monotonic() < deadline:
        if app.proc.poll() is not None:
            pytest.fail(f"wheelarm run exited during the task:\n{app.tail()}")
        status = app.get("/api/status")
        if not states or states[-1] != status["state"]:
            states.append(status["state"])
        if status["last_task"] is not None and status["state"] in FINAL_STATES:
            return status
        time.sleep(1.0)
    pytest.fail(
        f"the press task did not end within {TASK_LIMIT_S:.0f} s of wall time; "
        f"states so far: {' → '.join(states)}; last status: {status}"
    )


def test_a_touch_over_http_presses_that_button(running_app: RunningApp) -> None:
    app = running_app
    button, frame_seq = _visible_button(app)
    x, y = button["pixel"]
    status, body = app.call("POST", "/api/target", {"x": x, "y": y, "frame_seq": frame_seq})
    assert status == 202, body

    final = _wait_for_task_end(app)
    assert final["last_task"]["outcome"] == "done", final["last_task"]
    truth = app.get("/api/sim/truth")
    presses = truth["presses"]
    hits = [p for p in presses if p["button"] == button["id"] and p["registered"]]
    assert hits, f"button {button['id']} ({button['label']}) has no press: {presses}"
    assert len(presses) == len(hits), f"something else was pressed too: {presses}"
    assert not truth["collisions"], truth["collisions"]
    assert hits[0]["peak_force_n"] < 8.0

    _signal_and_expect_clean_exit(app, signal.SIGTERM)


def _signal_and_expect_clean_exit(app: RunningApp, sig: signal.Signals) -> None:
    sent = time.monotonic()
    app.proc.send_signal(sig)
    try:
        code = app.proc.wait(timeout=EXIT_LIMIT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"wheelarm run still running {EXIT_LIMIT_S} s after {sig.name}:\n{app.tail()}")
    took = time.monotonic() - sent
    assert code == 0, f"exit status {code} after {took:.1f} s:\n{app.tail()}"
    # The app logs every halt; this one is the signal handler's, before the stages stop.
    assert any("halt: signal received" in line for line in app.lines), app.tail()
    assert any("stopping (arm halted)" in line for line in app.lines), app.tail()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_halts_the_arm_and_exits_cleanly(sig: signal.Signals) -> None:
    app = RunningApp(["sim.clock=lockstep", f"sim.seed={SEED}"])
    try:
        deadline = time.monotonic() + FIRST_FRAME_LIMIT_S
        while not (app.get("/api/status")["powered"] and app.get("/api/status")["motion"]):
            assert time.monotonic() < deadline, f"the arm never reported in:\n{app.tail()}"
            time.sleep(0.2)
        _signal_and_expect_clean_exit(app, sig)
    finally:
        app.kill()


def _touch_central_button(app: RunningApp) -> dict[str, Any]:
    button, frame_seq = _visible_button(app)
    x, y = button["pixel"]
    status, body = app.call("POST", "/api/target", {"x": x, "y": y, "frame_seq": frame_seq})
    assert status == 202, body
    return button


def _wait_for_first_touch(app: RunningApp, limit_s: float = 60.0) -> None:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if app.get("/api/sim/truth")["force_n"] > 0.0:
            return
        status = app.get("/api/status")
        if status["last_task"] is not None and status["state"] in FINAL_STATES:
            pytest.fail(f"the task ended before the finger touched: {status['last_task']}")
        time.sleep(0.05)  # 20 Hz on each route: within the app's per-client rate limits
    pytest.fail(f"no touch within {limit_s:.0f} s on the real clock:\n{app.tail()}")


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGSTOP", "host_stall"])
def test_a_host_frozen_at_first_contact_stays_below_the_force_limit(how: str) -> None:
    """On the real clock the servos go on doing what they were last told while the app is
    frozen (the whole process stopped, or its event loop blocked): their watchdog must hold
    the force below the limit."""
    app = RunningApp([f"sim.seed={SEED}"])
    try:
        _touch_central_button(app)
        _wait_for_first_touch(app)
        if how == "SIGSTOP":
            app.proc.send_signal(signal.SIGSTOP)
            time.sleep(0.5)
            app.proc.send_signal(signal.SIGCONT)
        else:
            status, body = app.call(
                "POST", "/api/sim/fault", {"kind": "host_stall", "duration_s": 0.5}
            )
            assert status == 200, body
        final = _wait_for_task_end(app)
        truth = app.get("/api/sim/truth")
        limit = load_config(REPO / "config.yaml").task.max_force_n
        assert truth["max_force_n"] <= limit, (final["last_task"], truth["presses"])
        assert not truth["collisions"], truth["collisions"]
    finally:
        app.kill()
