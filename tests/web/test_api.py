"""The web API of docs/design.md §8 on the simulated app: auth, status, commands, stream, sim."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Awaitable, Callable
from typing import Any, get_args

import cv2
import numpy as np
import pytest
from aiohttp import ClientResponse
from aiohttp.test_utils import TestClient

from tests.web.conftest import ROOT, TOKEN, Harness
from wheelarm.app import App
from wheelarm.bench.control import IdealArm
from wheelarm.clock import LockstepClock
from wheelarm.config import load_config
from wheelarm.control.servo import MotionStatus
from wheelarm.drivers import (
    CameraDriver,
    ContactDriver,
    ContactReading,
    DriverContext,
    Frame,
    NoOptions,
    RangeDriver,
    RangeReading,
)
from wheelarm.web.pairing_qr import image_qr
from wheelarm.web.rate_limits import RateLimits
from wheelarm.web.server import PAIRING_KEY, create_web_app

STATUS_FIELDS = {
    "state",
    "powered",
    "joints_rad",
    "target",
    "map",
    "scale",
    "range_m",
    "contact",
    "fault",
    "motion",
    "last_task",
    "frame_seq",
}
# /api/status motion.motion: the motion layer's verdict on its last cycle (servo.MotionStatus).
MOTION_VERDICTS = set(get_args(MotionStatus))


async def test_status_has_the_contract_fields(harness: Harness) -> None:
    status = await harness.get_json("/api/status")
    assert set(status) >= STATUS_FIELDS
    assert status["state"] == "idle"
    assert len(status["joints_rad"]) == 5
    assert set(status["target"]) >= {"pixel", "camera_m", "tracking"}
    assert set(status["map"]) >= {"quality", "keyframes", "points"}
    assert set(status["scale"]) >= {"value", "samples"}
    # The GUI says "Scale sure" only on this flag (vision.scale_min_samples readings).
    assert status["scale"]["converged"] is False
    assert set(status["contact"]) >= {"force", "contact"}
    assert status["motion"]["motion"] in MOTION_VERDICTS
    assert status["frame_seq"] is not None
    assert 0.1 < status["range_m"] < 1.0  # the sim panel stands tens of cm ahead


async def test_status_has_the_same_shape_before_the_app_starts(harness: Harness) -> None:
    started = harness.app.status()
    not_started = App(harness.app.config, clock=LockstepClock(), token=TOKEN).status()
    assert set(not_started) == set(started)
    for block in ("target", "map", "scale"):
        assert set(not_started[block]) == set(started[block]), block
    assert not_started["scale"]["converged"] is False


async def test_without_the_token_there_is_no_image_and_no_control(harness: Harness) -> None:
    for path in ("/api/status", "/snapshot.jpg", "/stream.mjpg", "/ws", "/api/sim/truth"):
        resp = await harness.client.get(path)
        assert resp.status == 401, path
        assert resp.content_type == "application/json"
    for path in ("/api/stop", "/api/power", "/api/target", "/api/jog"):
        resp = await harness.client.post(path, json={})
        assert resp.status == 401, path
    resp = await harness.client.get("/api/status", headers={"Authorization": "Bearer wrong"})
    assert resp.status == 401
    resp = await harness.client.get(f"/api/status?token={TOKEN}")
    assert resp.status == 200
    page = await harness.client.get("/")
    assert page.status == 200


async def test_snapshot_is_the_current_camera_image(harness: Harness) -> None:
    resp = await harness.client.get("/snapshot.jpg", headers=harness.auth)
    assert resp.status == 200 and resp.content_type == "image/jpeg"
    image = cv2.imdecode(np.frombuffer(await resp.read(), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (480, 640, 3)
    assert float(image.std()) > 10.0  # a textured scene, not a blank frame
    seq = int(resp.headers["X-Frame-Seq"])
    assert seq == (await harness.get_json("/api/status"))["frame_seq"]


async def _read_part(resp: ClientResponse) -> tuple[int, bytes]:
    head = await asyncio.wait_for(resp.content.readuntil(b"\r\n\r\n"), 10)
    fields = dict(
        line.split(": ", 1) for line in head.decode().strip().splitlines() if ": " in line
    )
    body = await resp.content.readexactly(int(fields["Content-Length"]))
    await resp.content.readexactly(2)
    return int(fields["X-Frame-Seq"]), body


async def test_mjpeg_delivers_every_frame_to_a_fast_client(harness: Harness) -> None:
    resp = await harness.client.get("/stream.mjpg", headers=harness.auth)
    assert resp.status == 200
    assert resp.headers["Content-Type"].startswith("multipart/x-mixed-replace")
    period_s = 1.0 / harness.app.config.sim.camera_fps
    seqs = []
    for _ in range(8):
        await harness.clock.advance(period_s)
        seq, body = await _read_part(resp)
        assert body[:2] == b"\xff\xd8"
        seqs.append(seq)
    assert seqs == list(range(seqs[0], seqs[0] + 8))
    resp.close()


async def _raw_stream(harness: Harness) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    """A client with a tiny receive window, like a phone on a congested link."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8192)
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, (harness.client.host, harness.client.port))
    reader, writer = await asyncio.open_connection(sock=sock, limit=8192)
    writer.write(f"GET /stream.mjpg?token={TOKEN} HTTP/1.1\r\nHost: x\r\n\r\n".encode())
    await writer.drain()
    await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10)  # response headers
    return reader, writer


async def _raw_part(reader: asyncio.StreamReader) -> int:
    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10)
    text = head.decode(errors="replace")
    length = int(text.split("Content-Length: ")[1].split("\r\n")[0])
    seq = int(text.split("X-Frame-Seq: ")[1].split("\r\n")[0])
    await reader.readexactly(length + 2)
    return seq


async def test_mjpeg_skips_to_the_newest_frame_for_a_slow_client(harness: Harness) -> None:
    reader, writer = await _raw_stream(harness)
    period_s = 1.0 / harness.app.config.sim.camera_fps
    await harness.clock.advance(period_s)
    first = await _raw_part(reader)
    # The client reads nothing while 30 frames go by: they must not be queued up for it.
    await harness.clock.advance(30 * period_s)
    newest = harness.app.topics.frames.latest()
    assert newest is not None
    # Only what sits in the kernel's socket buffers (a frame or two) comes before the newest.
    seqs = [await _raw_part(reader)]
    while seqs[-1] != newest.seq:
        assert len(seqs) < 4, f"stale frames queued: {seqs} (newest {newest.seq})"
        seqs.append(await _raw_part(reader))
    assert newest.seq - first > 20
    writer.close()


async def test_bad_requests_get_a_clear_400_and_change_nothing(harness: Harness) -> None:
    before = await harness.get_json("/api/status")
    cases = [
        ("/api/power", {"on": "yes"}, "on: Input should be a valid boolean"),
        ("/api/target", {"x": 5000, "y": 10, "frame_seq": 1}, "outside the 640x480 image"),
        ("/api/target", {"x": 10}, "y: Field required"),
        ("/api/jog", {"linear": [2, 0, 0]}, "linear.0: Input should be less than or equal to 1"),
        ("/api/jog", {"linear": [0, 0]}, "linear"),
        ("/api/sim/fault", {"kind": "meteor"}, "meteor"),
    ]
    for path, body, fragment in cases:
        resp = await harness.post(path, body)
        assert resp.status == 400, (path, body, resp.status)
        assert fragment in (await resp.json())["error"], (path, await resp.text())
    resp = await harness.client.post(
        "/api/power",
        data=b"{not json",
        headers={**harness.auth, "Content-Type": "application/json"},
    )
    assert resp.status == 400 and "not valid JSON" in (await resp.json())["error"]
    after = await harness.get_json("/api/status")
    assert after["state"] == before["state"] and after["powered"] == before["powered"]


async def test_stop_halts_and_reports_stopped(harness: Harness) -> None:
    resp = await harness.post("/api/stop")
    assert resp.status == 200
    assert (await harness.get_json("/api/status"))["state"] == "stopped"


async def test_power_off_is_reported_by_the_arm(harness: Harness) -> None:
    assert (await harness.get_json("/api/status"))["powered"] is True
    resp = await harness.post("/api/power", {"on": False})
    assert resp.status == 200
    await harness.clock.advance(0.1)
    assert (await harness.get_json("/api/status"))["powered"] is False
    await harness.post("/api/power", {"on": True})
    await harness.clock.advance(0.1)
    assert (await harness.get_json("/api/status"))["powered"] is True


async def test_sim_truth_and_fault_injection(harness: Harness) -> None:
    truth = await harness.get_json("/api/sim/truth")
    for key in ("time_s", "camera_pose_base", "fingertip_base_m", "buttons", "presses"):
        assert key in truth
    assert np.asarray(truth["camera_pose_base"]).shape == (4, 4)
    visible = [b for b in truth["buttons"] if b["pixel"] is not None]
    assert visible, "the start pose must show the panel"
    resp = await harness.post("/api/sim/fault", {"kind": "sonar_dropout", "duration_s": 1.0})
    assert resp.status == 200
    await harness.clock.advance(0.5)
    status = await harness.get_json("/api/status")
    assert status["range_m"] is None
    await harness.clock.advance(1.0)
    status = await harness.get_json("/api/status")
    assert status["range_m"] is not None


async def test_jog_moves_the_camera_that_way_and_the_deadman_stops_it(harness: Harness) -> None:
    before = np.asarray((await harness.get_json("/api/sim/truth"))["camera_pose_base"])
    for _ in range(10):  # 10 Hz for 1 s, as the GUI streams while the stick is held
        resp = await harness.post("/api/jog", {"linear": [1.0, 0.0, 0.0], "angular": [0, 0, 0]})
        assert resp.status == 200, await resp.text()
        await harness.clock.advance(0.1)
    assert (await harness.get_json("/api/status"))["state"] == "jogging"
    after = np.asarray((await harness.get_json("/api/sim/truth"))["camera_pose_base"])
    moved_cam = before[:3, :3].T @ (after[:3, 3] - before[:3, 3])
    assert moved_cam[0] > 0.02  # camera x (right in the image) by several centimetres
    assert abs(moved_cam[1]) < 0.25 * moved_cam[0] and abs(moved_cam[2]) < 0.25 * moved_cam[0]
    config = harness.app.config
    await harness.clock.advance(config.control.jog_timeout_s + 1.0 / config.control.rate_hz)
    stopped_q = np.asarray((await harness.get_json("/api/sim/truth"))["joints_rad"])
    await harness.clock.advance(0.5)
    later_q = np.asarray((await harness.get_json("/api/sim/truth"))["joints_rad"])
    assert np.abs(later_q - stopped_q).max() < 1e-3
    assert (await harness.get_json("/api/status"))["state"] == "idle"


async def test_jogging_into_the_stretched_out_arm_slows_halts_and_says_so(
    aiohttp_client: Callable[..., Awaitable[TestClient]],
) -> None:
    # A faster jog reaches the stretched-out arm (~0.45 m straight up) in ~3 s of sim time.
    overrides = ["sim.clock=lockstep", "sim.seed=3", "control.jog_linear_speed_mps=0.2"]
    config = load_config(ROOT / "config.yaml", overrides)
    clock = LockstepClock()
    app = App(config, clock=clock, token=TOKEN)
    h = Harness(
        app, await aiohttp_client(create_web_app(app, rate_limits=RateLimits(enabled=False))), clock
    )
    await clock.advance(0.2)
    period_s = 1.0 / config.control.rate_hz
    up = {"linear": [0.0, -1.0, 0.0], "angular": [0, 0, 0]}  # camera -y: up in the image
    verdicts: list[str] = []
    status: dict[str, Any] = {}
    for cycle in range(500):  # 10 s of simulated time at most
        if cycle % 5 == 0:  # 10 Hz, as the GUI streams while the stick is held
            assert (await h.post("/api/jog", up)).status == 200
        await clock.advance(period_s)
        status = await h.get_json("/api/status")
        verdict = status["motion"]["motion"]
        if not verdicts or verdicts[-1] != verdict:
            verdicts.append(verdict)
        if verdict == "halt_singularity":
            break
    assert verdicts[0] == "ok" and verdicts[-1] == "halt_singularity", verdicts
    assert "decelerate_singularity" in verdicts and "joint_bound" not in verdicts, verdicts
    assert status["state"] == "jogging"  # halted while the stick is still held
    assert status["motion"]["condition"] >= config.control.singularity_halt
    assert abs(status["joints_rad"][2]) < 0.4  # the elbow nearly straight: stretched out

    # Pushing on does not move it further; the verdict stays.
    held = camera_position(await h.get_json("/api/sim/truth"))
    for _ in range(5):
        assert (await h.post("/api/jog", up)).status == 200
        await clock.advance(0.1)
        assert (await h.get_json("/api/status"))["motion"]["motion"] == "halt_singularity"
    assert np.linalg.norm(camera_position(await h.get_json("/api/sim/truth")) - held) < 1e-3

    # Back down (away from the singularity) moves again, unhindered.
    down = {"linear": [0.0, 1.0, 0.0], "angular": [0, 0, 0]}
    for _ in range(5):
        assert (await h.post("/api/jog", down)).status == 200
        await clock.advance(0.1)
    status = await h.get_json("/api/status")
    assert status["motion"]["motion"] == "ok", status["motion"]
    lowered_m = held[2] - camera_position(await h.get_json("/api/sim/truth"))[2]
    assert lowered_m > 0.01, f"the camera went down only {lowered_m * 1000:.1f} mm"

    # Released: after the deadman the stale command is the normal rest.
    await clock.advance(config.control.jog_timeout_s + 2 * period_s)
    status = await h.get_json("/api/status")
    assert status["state"] == "idle" and status["motion"]["motion"] == "stale_command"


def camera_position(truth: dict[str, Any]) -> np.ndarray:
    return np.asarray(truth["camera_pose_base"], dtype=float)[:3, 3]


async def test_a_zero_jog_after_stop_does_not_leave_stopped(harness: Harness) -> None:
    await harness.post("/api/stop")
    resp = await harness.post("/api/jog", {"linear": [0, 0, 0], "angular": [0, 0, 0]})
    assert resp.status == 200
    assert (await harness.get_json("/api/status"))["state"] == "stopped"
    resp = await harness.post("/api/jog", {"linear": [0.5, 0, 0], "angular": [0, 0, 0]})
    assert resp.status == 200
    await harness.clock.advance(0.1)
    assert (await harness.get_json("/api/status"))["state"] == "jogging"


async def test_status_reports_the_control_loop_period_rate_and_jitter(harness: Harness) -> None:
    await harness.clock.advance(1.0)
    motion = (await harness.get_json("/api/status"))["motion"]
    rate_hz = harness.app.config.control.rate_hz
    # The lockstep clock wakes the writer exactly on its schedule: period 1/rate, no jitter.
    assert motion["period_s"] == pytest.approx(1.0 / rate_hz, abs=1e-9)
    assert motion["rate_hz"] == pytest.approx(rate_hz, rel=1e-6)
    assert motion["jitter_p99_s"] == pytest.approx(0.0, abs=1e-9)
    assert motion["overruns"] == 0
    assert motion["compute_s"] >= 0.0


async def test_status_period_follows_the_configured_rate(
    aiohttp_client: Callable[..., Awaitable[TestClient]],
) -> None:
    config = load_config(ROOT / "config.yaml", ["sim.clock=lockstep", "control.rate_hz=80"])
    clock = LockstepClock()
    client = await aiohttp_client(
        create_web_app(App(config, clock=clock, token=TOKEN), rate_limits=RateLimits(enabled=False))
    )
    await clock.advance(1.0)
    resp = await client.get("/api/status", headers={"Authorization": f"Bearer {TOKEN}"})
    motion = (await resp.json())["motion"]
    assert motion["period_s"] == pytest.approx(1.0 / 80.0, abs=1e-9)
    assert motion["rate_hz"] == pytest.approx(80.0, rel=1e-6)


class _StandInCamera(CameraDriver):
    """A grey 30 fps camera that is not the simulator."""

    def __init__(self, context: DriverContext) -> None:
        super().__init__(NoOptions(), context)
        self.clock = context.clock
        cam = context.config.camera_model
        self.image = np.full((cam.height, cam.width, 3), 128, np.uint8)
        self.seq = -1

    async def next_frame(self, after_seq: int = -1) -> Frame:
        await self.clock.sleep(1.0 / 30.0)
        self.seq += 1
        return Frame(self.seq, self.clock.now(), self.image)


class _StandInRange(RangeDriver):
    async def read(self) -> RangeReading:
        await self.context.clock.sleep(1.0 / 16.0)
        return RangeReading(0.5, "ok", self.context.clock.now())


class _StandInContact(ContactDriver):
    async def read(self) -> ContactReading:
        return ContactReading(0.0, None, False, self.context.clock.now())


async def test_sim_endpoints_answer_404_with_non_sim_drivers(
    aiohttp_client: Callable[..., Awaitable[TestClient]], monkeypatch: pytest.MonkeyPatch
) -> None:
    config = load_config(ROOT / "config.yaml", ["sim.clock=lockstep"])
    clock = LockstepClock()

    def stand_in(kind: str, config: Any, context: DriverContext) -> Any:
        if kind == "camera":
            return _StandInCamera(context)
        if kind == "range":
            return _StandInRange(NoOptions(), context)
        if kind == "contact":
            return _StandInContact(NoOptions(), context)
        return IdealArm(context.clock, config)

    monkeypatch.setattr("wheelarm.app.create_driver", stand_in)
    app = App(config, clock=clock, token=TOKEN)
    client = await aiohttp_client(create_web_app(app, rate_limits=RateLimits(enabled=False)))
    await clock.advance(0.2)
    auth = {"Authorization": f"Bearer {TOKEN}"}
    status = await (await client.get("/api/status", headers=auth)).json()
    assert status["frame_seq"] is not None and status["powered"] is True  # the app runs
    for method, body in (("GET", None), ("POST", {"kind": "sonar_dropout"}), ("DELETE", None)):
        path = "/api/sim/truth" if method == "GET" else "/api/sim/fault"
        resp = await client.request(method, path, json=body, headers=auth)
        assert resp.status == 404, (method, path)
        assert "no simulator" in (await resp.json())["error"]


async def test_pairing_answers_the_link_and_its_code_only_when_run_made_one(
    harness: Harness,
) -> None:
    resp = await harness.client.get("/api/pairing")
    assert resp.status == 401
    # An app not started by `wheelarm run` has no link a phone can reach: a plain refusal.
    resp = await harness.client.get("/api/pairing", headers=harness.auth)
    assert resp.status == 404
    assert "no link for another phone" in (await resp.json())["error"]
    link = f"http://192.168.1.37:8080/#token={TOKEN}"
    harness.client.app[PAIRING_KEY].update({"link": link, "qr": image_qr(link)})
    body = await harness.get_json("/api/pairing")
    assert body["link"] == link
    assert body["qr"].startswith("data:image/svg+xml")
