"""The real ``wheelarm run`` (simulator drivers) as a subprocess, with a small REST client."""

from __future__ import annotations

import json
import os
import queue
import re
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 60.0
SERVING = re.compile(r"serving on port (\d+)")


def running_app(token: str, overrides: tuple[str, ...] = ()) -> Iterator[AppServer]:
    """A started `AppServer` for a fixture to yield (a start failure fails the test)."""
    server = AppServer(token, overrides)
    try:
        server.start()
    except RuntimeError as exc:
        pytest.fail(str(exc))
    yield server
    server.stop()


class AppServer:
    """``wheelarm run --port 0`` on 127.0.0.1 with a known token; stopped with SIGTERM."""

    def __init__(self, token: str, overrides: tuple[str, ...] = ()) -> None:
        self.token = token
        self.overrides = overrides
        self.port = 0
        self.proc: subprocess.Popen[str] | None = None
        self.output: list[str] = []

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> AppServer:
        code = "import sys; from wheelarm.cli import main; sys.exit(main(sys.argv[1:]))"
        cmd = [sys.executable, "-c", code, "run", "--host", "127.0.0.1", "--port", "0"]
        for item in self.overrides:
            cmd += ["--set", item]
        env = {**os.environ, "WHEELARM_TOKEN": self.token}
        self.proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._pump, args=(lines,), daemon=True).start()
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            if line is None:
                break
            found = SERVING.search(line)
            if found:
                self.port = int(found.group(1))
                return self
        self.stop()
        raise RuntimeError("wheelarm run did not start:\n" + "".join(self.output[-40:]))

    def _pump(self, lines: queue.Queue[str | None]) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            lines.put(line)
        lines.put(None)

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)

    # REST ----------------------------------------------------------------------------------

    def request(
        self,
        method: str,
        path: str,
        body: Any = None,
        token: str | None = "default",
        client_key: str | None = None,
    ) -> tuple[int, Any]:
        """One request; ``client_key`` (a phone's hello) makes it count as that phone's."""
        headers = {"Content-Type": "application/json"}
        use = self.token if token == "default" else token
        if use is not None:
            headers["Authorization"] = f"Bearer {use}"
        if client_key is not None:
            headers["X-Wheelarm-Client"] = client_key
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, headers=headers, method=method)
        try:
            with urllib.request.urlopen(req, timeout=10) as resp:
                raw = resp.read()
                status = resp.status
        except urllib.error.HTTPError as err:
            raw = err.read()
            status = err.code
        try:
            return status, json.loads(raw)
        except ValueError:
            return status, raw

    def get(self, path: str) -> Any:
        status, body = self.request("GET", path)
        assert status == 200, f"GET {path}: {status} {body}"
        return body

    def post(self, path: str, body: Any = None, client_key: str | None = None) -> tuple[int, Any]:
        return self.request("POST", path, body if body is not None else {}, client_key=client_key)

    def truth(self) -> dict[str, Any]:
        return self.get("/api/sim/truth")

    def status(self) -> dict[str, Any]:
        return self.get("/api/status")

    def wait_sim_time(self, dt_s: float, timeout_s: float = 20.0) -> dict[str, Any]:
        """Wait until simulated time has advanced by ``dt_s``; returns the truth then."""
        start = self.truth()["time_s"]
        deadline = time.monotonic() + timeout_s
        while True:
            truth = self.truth()
            if truth["time_s"] >= start + dt_s:
                return truth
            assert time.monotonic() < deadline, "simulated time does not advance"
            time.sleep(0.02)


def camera_pose(truth: dict[str, Any]) -> np.ndarray:
    return np.asarray(truth["camera_pose_base"], dtype=float)


def button_radius_px(truth: dict[str, Any], button: dict[str, Any], focal_px: float) -> float:
    """Apparent radius of a button in the current image (pinhole, nominal focal length)."""
    pose = camera_pose(truth)
    center_cam = pose[:3, :3].T @ (np.asarray(button["center_base_m"]) - pose[:3, 3])
    return float(focal_px * button["radius_m"] / center_cam[2])
