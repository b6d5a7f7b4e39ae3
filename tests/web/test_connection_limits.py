"""Connection caps that drop strangers first, and a rate limit on every route but STOP."""

from __future__ import annotations

import asyncio
import contextlib
import errno
import http.client
import logging
import math
import os
import resource
import select
import socket
import sys
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from aiohttp.test_utils import TestClient

from tests.web.conftest import TOKEN, _config
from wheelarm.app import App
from wheelarm.bench.load import client_address
from wheelarm.bench.realtime import SERVING, ApiClient, ChildProcess, first_view, served_app
from wheelarm.bench.realtime import TOKEN as REALTIME_TOKEN
from wheelarm.bench.task import PreparedTrial, prepare_trial
from wheelarm.clock import LockstepClock
from wheelarm.config import load_config
from wheelarm.web import connections
from wheelarm.web.connections import ConnectionGuard, GuardedSockSite
from wheelarm.web.rate_limits import LIMITS, REFUSAL_DELAY_S, RateLimits
from wheelarm.web.server import create_web_app, make_runner

HOST = "127.0.0.1"
READ_LIMIT_S = 20.0  # generous: only a hang reaches it


@pytest.fixture
async def small_server() -> AsyncIterator[tuple[int, ConnectionGuard]]:
    app = App(_config().model_copy(deep=True), clock=LockstepClock(), token=TOKEN)
    runner = make_runner(create_web_app(app, rate_limits=RateLimits(enabled=False)), 1.5)
    await runner.setup()
    sock = socket.create_server((HOST, 0))
    guard = ConnectionGuard(max_connections=6, max_per_address=4)
    await GuardedSockSite(runner, sock, guard).start()
    try:
        yield sock.getsockname()[1], guard
    finally:
        await runner.cleanup()


async def status_over(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> bytes:
    head = f"GET /api/status HTTP/1.1\r\nHost: {HOST}\r\nAuthorization: Bearer {TOKEN}\r\n\r\n"
    writer.write(head.encode())
    await writer.drain()
    async with asyncio.timeout(READ_LIMIT_S):
        head_bytes = await reader.readuntil(b"\r\n\r\n")
        length = next(
            int(line.split(b":")[1])
            for line in head_bytes.split(b"\r\n")
            if line.lower().startswith(b"content-length:")
        )
        await reader.readexactly(length)  # the body too: the connection is kept for the next
    return head_bytes


async def test_strangers_are_dropped_to_make_room_and_the_paired_phone_is_served(
    small_server: tuple[int, ConnectionGuard],
) -> None:
    port, guard = small_server
    paired = await asyncio.open_connection(HOST, port)
    assert (await status_over(*paired)).startswith(b"HTTP/1.1 200")
    strangers = [await asyncio.open_connection(HOST, port) for _ in range(10)]
    try:
        # Every one of them was accepted, each in turn pushing out an older idle stranger.
        for _ in range(100):
            if len(guard.open) <= guard.max_per_address:
                break
            await asyncio.sleep(0.01)
        assert len(guard.open) == guard.max_per_address
        # The paired connection was never the one dropped: it answers still.
        assert (await status_over(*paired)).startswith(b"HTTP/1.1 200")
        assert sum(h.paired for h in guard.open) == 1
    finally:
        for _, writer in [*strangers, paired]:
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()


def test_every_route_has_a_rate_but_stop() -> None:
    limits = RateLimits()
    stops = [limits.allow("10.0.0.2", "/api/stop", controller=False) for _ in range(500)]
    assert all(stops)
    paths = ("/api/status", "/api/buttons", "/api/target", "/api/sim/fault", "/ws", "/")
    for i, path in enumerate(paths):
        answers = [limits.allow(f"10.0.2.{i}", path, controller=False) for _ in range(500)]
        assert not all(answers), path
        assert any(answers), path
    assert {prefix for prefix, _ in LIMITS} >= {"/api/buttons", "/stream.mjpg", "/snapshot.jpg"}


def test_a_crowd_polling_buttons_cannot_starve_the_controller() -> None:
    limits = RateLimits()
    crowd = [f"10.0.1.{i}" for i in range(20)]
    for _ in range(20):
        for address in crowd:
            limits.allow(address, "/api/buttons", controller=False)
    # The crowd has spent the shared allowance: a newcomer waits, the controller does not.
    assert not limits.allow("10.0.1.99", "/api/buttons", controller=False)
    assert limits.allow("10.0.0.7", "/api/buttons", controller=True)


# --- On the wall clock: ``wheelarm run`` as a user starts it, a crowd of strangers around it. ---

CONFIG = Path(__file__).resolve().parents[2] / "config.yaml"
SEED = 1
STRANGERS = 300
VIEWERS = 20
STATUS_LIMIT_S = 5.0  # the phone's GUI gives up on a status answer later than this
PRESS_LIMIT_S = 90.0
REOPEN_PERIOD_S = 1.0  # how soon the strangers reopen what the server closed
FILE_LIMIT = 1024  # deploy/wheelarm.service's LimitNOFILE, for the app's process


class Strangers:
    """``count`` unauthenticated connections, each from a loopback address of its own: half of
    them silent, half stopped in the middle of a request head. Whichever the server closes is
    opened again within ``period_s`` (as a slow-loris tool tops its sockets up), so ``count``
    are held open all along (``socks``: those open now)."""

    def __init__(self, port: int, count: int, period_s: float = REOPEN_PERIOD_S) -> None:
        self.port, self.count, self.period_s = port, count, period_s
        self.socks: dict[int, socket.socket] = {}
        self.reopened = 0
        self.failed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="strangers", daemon=True)

    def _open(self, index: int) -> None:
        sock = socket.socket()
        sock.setblocking(True)
        sock.settimeout(5.0)
        try:
            sock.bind((client_address(100 + index), 0))
            sock.connect((HOST, self.port))
            if index % 2:
                sock.sendall(b"GET /api/status HTTP/1.1\r\nHost: x\r\nX-Slow: ")
        except OSError:
            self.failed += 1
            sock.close()
            return
        sock.setblocking(False)
        self.socks[index] = sock

    def _run(self) -> None:
        while not self._stop.is_set():
            closed = [i for i in range(self.count) if i not in self.socks]
            ready = select.select(list(self.socks.values()), [], [], 0.0)[0]
            for i, sock in list(self.socks.items()):
                if sock in ready:  # data or EOF: the server let it go
                    sock.close()
                    del self.socks[i]
                    closed.append(i)
            for i in closed:
                if self._stop.is_set():
                    break
                self._open(i)
                self.reopened += 1
            self._stop.wait(self.period_s)

    def __enter__(self) -> Strangers:
        self._thread.start()  # it opens them all, then keeps them open
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=15)
        for sock in self.socks.values():
            sock.close()


class Viewers:
    """``count`` paired phones that do not control the arm, each of its own address, asking
    for ``/api/buttons`` as fast as the server answers them."""

    def __init__(self, port: int, count: int) -> None:
        self.port = port
        self.answered = 0
        self.throttled = 0
        self.not_ready = 0
        self.errors: dict[str, int] = {}
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._run, args=(i,), daemon=True) for i in range(count)
        ]

    def _run(self, index: int) -> None:
        conn = None
        while not self._stop.is_set():
            try:
                if conn is None:
                    conn = http.client.HTTPConnection(
                        HOST, self.port, timeout=10, source_address=(client_address(60 + index), 0)
                    )
                auth = {"Authorization": f"Bearer {REALTIME_TOKEN}"}
                conn.request("GET", "/api/buttons", headers=auth)
                answer = conn.getresponse()
                body = answer.read()
                if answer.status == 200:
                    self.answered += 1
                elif answer.status == 429:
                    self.throttled += 1
                elif answer.status == 503 and b"no camera image yet" in body:
                    self.not_ready += 1  # the app just started: its first frame is on its way
                else:
                    self._error(f"{answer.status} {body[:120]!r}")
            except OSError as exc:
                self._error(type(exc).__name__)
                if conn is not None:
                    conn.close()
                conn = None
        if conn is not None:
            conn.close()

    def _error(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1

    def __enter__(self) -> Viewers:
        for thread in self._threads:
            thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=15)


@dataclass
class Press:
    outcome: str | None
    reason: str
    rates_hz: list[float]
    status_s: list[float]
    overruns: int | None


def press_on_the_wall_clock(api: ApiClient, prepared: PreparedTrial) -> Press:
    """The paired phone touches a visible button, then asks for the status every 0.25 s, as
    its GUI does, until the press has ended."""
    _, visible = first_view(api, prepared.targets, limit_s=60.0)
    time.sleep(1.0)  # the sensors fill, as in the bench
    truth = api.get("/api/sim/truth")
    pixel = truth["buttons"][visible[0]]["pixel"]
    body = {"x": pixel[0], "y": pixel[1], "frame_seq": truth["frame_seq"]}
    code, reply = api.call("POST", "/api/target", body)
    assert code == 202, reply
    rates: list[float] = []
    latencies: list[float] = []
    touched_s = time.monotonic()
    while time.monotonic() - touched_s < PRESS_LIMIT_S:
        time.sleep(0.25)
        asked_s = time.monotonic()
        status = api.get("/api/status")
        latencies.append(time.monotonic() - asked_s)
        rate = (status.get("motion") or {}).get("rate_hz")
        if rate is not None and math.isfinite(rate):
            rates.append(float(rate))
        last = status["last_task"]
        if last is not None and status["state"] in ("done", "aborted", "stopped", "fault"):
            return Press(
                last.get("outcome"),
                str(last.get("reason", "")),
                rates,
                latencies,
                (status.get("motion") or {}).get("overruns"),
            )
    api.call("POST", "/api/stop", {})
    return Press(None, "timed out", rates, latencies, None)


@contextlib.contextmanager
def wheelarm_run() -> Iterator[tuple[ApiClient, ChildProcess, PreparedTrial]]:
    """``wheelarm run`` on the simulator (its world inside, as a plain start), open files
    limited as the systemd unit limits them."""
    config = load_config(CONFIG)
    prepared = prepare_trial(config, SEED)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(FILE_LIMIT, hard), hard))
    try:
        served = served_app(str(CONFIG), [], SEED, prepared, None, world_in_app=True)
        with served as (api, app, _):
            resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
            yield api, app, prepared
    finally:
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))


def assert_clean_log(app: ChildProcess) -> None:
    log = "".join(app.lines)
    assert "Traceback" not in log, log[-3000:]
    assert REALTIME_TOKEN not in log


@pytest.mark.slow
def test_300_idle_and_half_sent_strangers_while_the_paired_phone_presses() -> None:
    with wheelarm_run() as (api, app, prepared):
        port = int(api.base.rsplit(":", 1)[1])
        with Strangers(port, STRANGERS) as strangers:
            time.sleep(2.0)  # all of them connected, the server's caps at work
            press = press_on_the_wall_clock(api, prepared)
            held = len(strangers.socks)
        summary = (
            f"{press.outcome} ({press.reason}); rate_hz min {min(press.rates_hz, default=0):.1f}"
            f" mean {sum(press.rates_hz) / max(1, len(press.rates_hz)):.1f}; status max"
            f" {max(press.status_s, default=0):.3f} s over {len(press.status_s)}; overruns"
            f" {press.overruns}; strangers held {held}, reopened {strangers.reopened},"
            f" failed {strangers.failed}; app log {sum(map(len, app.lines))} bytes"
        )
        print(summary)
        assert press.outcome == "done", summary
        assert held >= STRANGERS - 10, summary  # the crowd was there all along
        assert press.status_s and max(press.status_s) < STATUS_LIMIT_S, summary
        # The loop's rate is printed, not judged: how far it dips depends on the machine's
        # speed and load, which a test must not (measured: docs/benchmarks.md).
    assert_clean_log(app)


@pytest.mark.slow
def test_20_view_only_phones_polling_buttons_flat_out_do_not_stop_a_press() -> None:
    with wheelarm_run() as (api, app, prepared):
        port = int(api.base.rsplit(":", 1)[1])
        with Viewers(port, VIEWERS) as viewers:
            press = press_on_the_wall_clock(api, prepared)
        summary = (
            f"{press.outcome} ({press.reason}); rate_hz min {min(press.rates_hz, default=0):.1f};"
            f" buttons answered {viewers.answered}, throttled {viewers.throttled}, before the first"
            f" frame {viewers.not_ready},"
            f" errors {viewers.errors}; app log {sum(map(len, app.lines))} bytes"
        )
        print(summary)
        assert press.outcome == "done", summary
        assert viewers.answered > 0 and viewers.throttled > 0, summary  # flat out, and limited
        assert not viewers.errors, summary
    assert_clean_log(app)


@pytest.mark.slow
def test_under_a_low_file_limit_the_phone_is_served_and_the_accept_loop_logs_little() -> None:
    # Tighter than the Pi (256 open files): 128, for an app that holds about 90 itself.
    # Set in the child alone: this process may hold more than that from the tests before.
    limited = (
        "import resource, runpy, sys; "
        "hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]; "
        "resource.setrlimit(resource.RLIMIT_NOFILE, (128, hard)); "
        "sys.argv = ['wheelarm', *sys.argv[1:]]; "
        "runpy.run_module('wheelarm.cli', run_name='__main__')"
    )
    app = ChildProcess(
        [
            *(sys.executable, "-c", limited, "run", "--config", str(CONFIG)),
            *("--host", HOST, "--port", "0"),
            *("--set", f"web.token={REALTIME_TOKEN}", "--set", "sim.clock=realtime"),
        ],
        cwd=CONFIG.parent,
    )
    try:
        port = int(app.wait_for(SERVING, 120.0, "wheelarm run").group(1))
        # The phone's GUI keeps its connection (a browser does): once paired, never dropped.
        phone = http.client.HTTPConnection(HOST, port, timeout=STATUS_LIMIT_S)
        auth = {"Authorization": f"Bearer {REALTIME_TOKEN}"}
        latencies: list[float] = []
        started_s = time.monotonic()
        with Strangers(port, STRANGERS) as strangers:
            deadline_s = time.monotonic() + 12.0  # past the idle timeout: both ways of closing
            while time.monotonic() < deadline_s:
                asked_s = time.monotonic()
                phone.request("GET", "/api/status", headers=auth)
                answer = phone.getresponse()
                assert answer.status == 200 and answer.read()
                latencies.append(time.monotonic() - asked_s)
                time.sleep(0.25)
            held = len(strangers.socks)
        phone.close()
        files = len(os.listdir(f"/proc/{app.proc.pid}/fd"))
    finally:
        app.stop()
    elapsed_s = time.monotonic() - started_s
    log = "".join(line for line in app.lines if "aiohttp.access" not in line)
    accept_lines = [line for line in log.splitlines() if "accept" in line]
    print(
        f"status max {max(latencies):.3f} s over {len(latencies)}; strangers held {held},"
        f" reopened {strangers.reopened}, failed {strangers.failed}; app files {files};"
        f" log {len(log)} bytes, {len(accept_lines)} lines of the accept loop in {elapsed_s:.0f} s"
    )
    assert max(latencies) < 1.0, latencies
    # When the table does fill (the app's own files come and go), one line per interval.
    assert len(accept_lines) <= elapsed_s / connections.ACCEPT_LOG_INTERVAL_S + 1, accept_lines
    assert "open-file limit 128, below the 512 wanted" in log, log
    assert "Traceback" not in log, log[-3000:]


def test_the_accept_loops_errors_are_one_line_per_interval(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    now = [100.0]
    monkeypatch.setattr(connections.time, "monotonic", lambda: now[0])
    loop = asyncio.new_event_loop()
    try:
        handler = connections.AcceptErrorLog(None)
        loop.set_exception_handler(handler)
        full = OSError(errno.EMFILE, "Too many open files")
        context = {"message": connections.ACCEPT_OUT_OF_FILES, "exception": full}
        with caplog.at_level(logging.INFO):
            for _ in range(500):  # what one second of a crowd at a full file table makes
                loop.call_exception_handler(dict(context))
            now[0] += connections.ACCEPT_LOG_INTERVAL_S / 2
            for _ in range(500):
                loop.call_exception_handler(dict(context))
            now[0] += connections.ACCEPT_LOG_INTERVAL_S
            loop.call_exception_handler(dict(context))
            # Another error of the loop's is not the accept loop's: it is logged as before.
            loop.call_exception_handler({"message": "something else"})
    finally:
        loop.close()
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3, lines
    assert "Too many open files" in lines[0] and "(1 times" in lines[0]
    assert "(1000 times since the last such line)" in lines[1]
    assert lines[2] == "something else"
    assert all(r.exc_info is None for r in caplog.records[:2])


def test_the_units_file_limit_fits_the_connection_caps() -> None:
    unit = (CONFIG.parent / "deploy" / "wheelarm.service").read_text()
    limits = [
        int(line.split("=", 1)[1]) for line in unit.splitlines() if line.startswith("LimitNOFILE=")
    ]
    assert limits and limits[0] >= connections.FILES_WANTED > connections.MAX_CONNECTIONS


async def test_a_caller_asking_again_at_once_waits_for_its_429(
    aiohttp_client: Callable[..., Awaitable[TestClient]],
) -> None:
    app = App(_config().model_copy(deep=True), clock=LockstepClock(), token=TOKEN)
    client = await aiohttp_client(create_web_app(app))  # the rates as wheelarm run has them
    auth = {"Authorization": f"Bearer {TOKEN}"}
    # /api/buttons: a burst of 8, then 4 a second; the answers before the refusal do not matter
    # (no camera image yet), only that the rate is checked first.
    for _ in range(100):
        asked_s = time.monotonic()
        answer = await client.get("/api/buttons", headers=auth)
        waited_s = time.monotonic() - asked_s
        if answer.status == 429:
            break
    assert answer.status == 429 and answer.headers["Retry-After"] == "1"
    assert waited_s >= REFUSAL_DELAY_S
    # STOP has no rate: never refused, never kept waiting.
    asked_s = time.monotonic()
    assert (await client.post("/api/stop", json={}, headers=auth)).status == 200
    assert time.monotonic() - asked_s < REFUSAL_DELAY_S
