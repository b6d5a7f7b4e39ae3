"""A stranger's headers, connections and framing against the real server on loopback: no 5xx,
no traceback, a bounded log, the token in no form in it."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import io
import logging
import re
import socket
import urllib.parse
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from aiohttp import ClientSession

from tests.web.conftest import TOKEN, _config
from wheelarm.app import App
from wheelarm.clock import LockstepClock
from wheelarm.web.auth import ws_token_protocol
from wheelarm.web.connections import ConnectionGuard, GuardedSockSite
from wheelarm.web.log_guard import LogGuard
from wheelarm.web.rate_limits import RateLimits
from wheelarm.web.server import create_web_app, make_runner

HOST = "127.0.0.1"  # loopback only
LOG_BYTES_PER_REQUEST = 1024  # the bound this test holds every hostile request to
READ_LIMIT_S = 20.0  # generous: a slow machine answers late, never wrongly
B64_TOKEN = base64.urlsafe_b64encode(TOKEN.encode()).decode().rstrip("=")


@dataclass
class Served:
    port: int
    log: io.StringIO
    guard: ConnectionGuard


@pytest.fixture
async def served() -> AsyncIterator[Served]:
    """``wheelarm run``'s server stack (runner, guarded site, log guard) on a loopback port."""
    app = App(_config().model_copy(deep=True), clock=LockstepClock(), token=TOKEN)
    # The rates are tested on their own: here every request must reach the code it attacks.
    web_app = create_web_app(app, rate_limits=RateLimits(enabled=False))
    runner = make_runner(web_app, 1.5)
    await runner.setup()
    sock = socket.create_server((HOST, 0))
    guard = ConnectionGuard()
    site = GuardedSockSite(runner, sock, guard)
    await site.start()
    log = io.StringIO()
    handler = logging.StreamHandler(log)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    handler.addFilter(LogGuard(TOKEN))
    root = logging.getLogger()
    root.addHandler(handler)
    old_level = root.level
    root.setLevel(logging.INFO)
    try:
        yield Served(sock.getsockname()[1], log, guard)
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
        await runner.cleanup()


def request(
    head: str, *headers: str, body: bytes = b"", raw_headers: bytes = b"", auth: bool = False
) -> bytes:
    lines = [head, f"Host: {HOST}", *headers]
    if auth:
        lines.append(f"Authorization: Bearer {TOKEN}")
    return ("\r\n".join(lines) + "\r\n").encode() + raw_headers + b"\r\n" + body


def cases() -> list[tuple[str, bytes, bool]]:
    """(name, bytes sent, whether to hang up right after sending) — 60+ of them."""
    get = "GET /api/status HTTP/1.1"
    post = "POST /api/stop HTTP/1.1"
    json_ct = "Content-Type: application/json"
    bad = b"\xff\xfe"
    return [
        (
            "bearer of bad bytes",
            request(get, raw_headers=b"Authorization: Bearer " + bad + b"\r\n"),
            False,
        ),
        (
            "bearer of bad bytes with token path",
            request("GET /ws HTTP/1.1", raw_headers=b"Authorization: Bearer \xff\r\n"),
            False,
        ),
        (
            "subprotocol with e-acute",
            request(
                "GET /ws HTTP/1.1",
                raw_headers="Sec-WebSocket-Protocol: wheelarm.bearer.é\r\n".encode(),
            ),
            False,
        ),
        (
            "subprotocol not base64",
            request("GET /ws HTTP/1.1", "Sec-WebSocket-Protocol: wheelarm.bearer.!!!!"),
            False,
        ),
        (
            "subprotocol 5000 commas",
            request("GET /ws HTTP/1.1", "Sec-WebSocket-Protocol: " + "," * 5000),
            False,
        ),
        (
            "only the token subprotocol",
            request(
                "GET /ws HTTP/1.1",
                "Upgrade: websocket",
                "Connection: Upgrade",
                "Sec-WebSocket-Version: 13",
                "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
                f"Sec-WebSocket-Protocol: {ws_token_protocol(TOKEN)}",
            ),
            True,
        ),
        (
            "token subprotocol and junk",
            request(
                "GET /ws HTTP/1.1",
                "Upgrade: websocket",
                "Connection: Upgrade",
                "Sec-WebSocket-Version: 13",
                "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
                f"Sec-WebSocket-Protocol: x, {ws_token_protocol(TOKEN)}, y",
            ),
            True,
        ),
        (
            "ws without a key",
            request("GET /ws HTTP/1.1", "Upgrade: websocket", "Connection: Upgrade", auth=True),
            False,
        ),
        (
            "ws version 99",
            request(
                "GET /ws HTTP/1.1",
                "Upgrade: websocket",
                "Connection: Upgrade",
                "Sec-WebSocket-Version: 99",
                "Sec-WebSocket-Key: x",
                auth=True,
            ),
            False,
        ),
        (
            "upgrade on status",
            request(get, "Upgrade: websocket", "Connection: Upgrade", auth=True),
            False,
        ),
        (
            "h2c upgrade",
            request(
                get,
                "Upgrade: h2c",
                "Connection: Upgrade, HTTP2-Settings",
                "HTTP2-Settings: AAMAAABkAAQAAP__",
            ),
            False,
        ),
        ("static name 8000 long", request("GET /static/" + "a" * 8000 + " HTTP/1.1"), False),
        ("static name 300 long", request("GET /static/" + "a" * 300 + " HTTP/1.1"), False),
        ("static NUL", request("GET /static/%00 HTTP/1.1"), False),
        ("static traversal", request("GET /static/..%2f..%2f..%2fetc/passwd HTTP/1.1"), False),
        ("static dotdot", request("GET /static/../../etc/passwd HTTP/1.1"), False),
        ("bad percent escape", request("GET /api/%zz HTTP/1.1", auth=True), False),
        ("raw bytes in path", b"GET /api/\xff\xfe HTTP/1.1\r\nHost: x\r\n\r\n", False),
        ("origin of an unclosed IPv6", request(get, "Origin: http://[::1", auth=True), False),
        ("origin null", request(get, "Origin: null", auth=True), False),
        ("origin 4000 long", request(get, "Origin: http://" + "o" * 4000, auth=True), False),
        (
            "origin bad bytes",
            request(get, raw_headers=b"Origin: http://\xff\r\n", auth=True),
            False,
        ),
        ("host bad bytes", b"GET /api/status HTTP/1.1\r\nHost: \xff\r\n\r\n", False),
        ("host unclosed IPv6", b"GET /api/status HTTP/1.1\r\nHost: [::1\r\n\r\n", False),
        ("no host", b"GET /api/status HTTP/1.1\r\n\r\n", False),
        (
            "client key bad bytes",
            request(
                post,
                json_ct,
                "Content-Length: 2",
                raw_headers=b"X-Wheelarm-Client: \xff\r\n",
                body=b"{}",
                auth=True,
            ),
            False,
        ),
        (
            "client key bad bytes on jog",
            request(
                "POST /api/jog HTTP/1.1",
                json_ct,
                "Content-Length: 2",
                raw_headers=b"X-Wheelarm-Client: \xff\r\n",
                body=b"{}",
                auth=True,
            ),
            False,
        ),
        (
            "client key 7000 long",
            request(
                "POST /api/jog HTTP/1.1",
                json_ct,
                "Content-Length: 2",
                "X-Wheelarm-Client: " + "k" * 7000,
                body=b"{}",
                auth=True,
            ),
            False,
        ),
        (
            "content type bad bytes",
            request(
                post,
                "Content-Length: 2",
                raw_headers=b"Content-Type: application/\xff\r\n",
                body=b"{}",
                auth=True,
            ),
            False,
        ),
        (
            "charset bad bytes",
            request(
                post,
                "Content-Length: 2",
                raw_headers=b"Content-Type: application/json; charset=\xff\r\n",
                body=b"{}",
                auth=True,
            ),
            False,
        ),
        (
            "basic auth",
            request(
                get, "Authorization: Basic " + base64.b64encode(b"a:" + TOKEN.encode()).decode()
            ),
            False,
        ),
        ("empty bearer", request(get, "Authorization: Bearer "), False),
        (
            "bearer with NUL",
            request(get, raw_headers=b"Authorization: Bearer " + TOKEN.encode() + b"\x00\r\n"),
            False,
        ),
        ("two authorizations", request(get, "Authorization: Bearer nope", auth=True), False),
        ("header 9000 long", request(get, "X-Junk: " + "j" * 9000), False),
        ("header line 100 KB", request(get, "X-Junk: " + "j" * 100_000), False),
        ("1000 headers", request(get, *[f"X-H{i}: v" for i in range(1000)]), False),
        ("NUL in a header", request(get, raw_headers=b"X-Junk: a\x00b\r\n"), False),
        ("CR in a header", request(get, raw_headers=b"X-Junk: a\rb\r\n"), False),
        ("folded header", request(get, raw_headers=b"X-Junk: a\r\n b\r\n"), False),
        ("space before colon", request(get, raw_headers=b"Host : x\r\n"), False),
        ("bad header name", request(get, raw_headers=b"X(J)unk: a\r\n"), False),
        ("cookie 8 KB", request(get, "Cookie: c=" + "c" * 8000), False),
        (
            "bad range on a file",
            request("GET /static/app.js HTTP/1.1", "Range: bytes=99999999-0"),
            False,
        ),
        (
            "bad date on a file",
            request("GET /static/app.js HTTP/1.1", "If-Modified-Since: \x7f never"),
            False,
        ),
        (
            "bad accept-encoding",
            request("GET / HTTP/1.1", "Accept-Encoding: " + ";q=" * 500),
            False,
        ),
        ("content length negative", request(post, json_ct, "Content-Length: -1", auth=True), False),
        ("content length text", request(post, json_ct, "Content-Length: abc", auth=True), False),
        (
            "two content lengths",
            request(post, json_ct, "Content-Length: 2", "Content-Length: 3", body=b"{}", auth=True),
            False,
        ),
        (
            "length and chunked",
            request(
                post,
                json_ct,
                "Content-Length: 2",
                "Transfer-Encoding: chunked",
                body=b"{}",
                auth=True,
            ),
            False,
        ),
        (
            "bad chunk",
            request(
                post,
                json_ct,
                "Transfer-Encoding: chunked",
                body=b"zz\r\n{}\r\n0\r\n\r\n",
                auth=True,
            ),
            False,
        ),
        (
            "huge chunk size",
            request(
                post,
                json_ct,
                "Transfer-Encoding: chunked",
                body=b"ffffffffffffffff\r\n{}",
                auth=True,
            ),
            True,
        ),
        (
            "body over the limit",
            request(
                post, json_ct, "Content-Length: 20000", body=b"{" + b" " * 19998 + b"}", auth=True
            ),
            False,
        ),
        (
            "expect continue over the limit",
            request(post, json_ct, "Content-Length: 99999999", "Expect: 100-continue", auth=True),
            False,
        ),
        (
            "hang-up mid-body",
            request(post, json_ct, "Content-Length: 1000", body=b'{"pad": "', auth=True),
            True,
        ),
        (
            "hang-up mid-body on target",
            request(
                "POST /api/target HTTP/1.1",
                json_ct,
                "Content-Length: 900",
                body=b'{"x": 1',
                auth=True,
            ),
            True,
        ),
        (
            "1 MB after connection close",
            request("GET /nope HTTP/1.1", "Connection: close") + b"\xff" * 1_000_000,
            False,
        ),
        (
            "1 MB of garbage after a good request",
            request(get, auth=True) + b"GARBAGE " * 125_000,
            False,
        ),
        ("wrong method", request("PUT /api/status HTTP/1.1", auth=True), False),
        ("unknown path", request("GET /nope HTTP/1.1"), False),
        ("unknown api path with token", request("GET /api/nope HTTP/1.1", auth=True), False),
        (
            "token in the query of an unknown path",
            request(f"GET /api/nope?token={TOKEN} HTTP/1.1"),
            False,
        ),
        (
            "token percent-encoded in a query",
            request(f"GET /api/nope?x=1&token={urllib.parse.quote(TOKEN, safe='')} HTTP/1.1"),
            False,
        ),
        ("token base64 in a query", request(f"GET /api/nope?t={B64_TOKEN} HTTP/1.1"), False),
        ("query bad bytes", b"GET /api/status?token=\xff HTTP/1.1\r\nHost: x\r\n\r\n", False),
        (
            "query 5000 parameters",
            request(
                "GET /api/status?" + "&".join(f"a{i}=1" for i in range(5000)) + " HTTP/1.1",
                auth=True,
            ),
            False,
        ),
        ("absolute URI", request("GET http://evil.example/api/status HTTP/1.1", auth=True), False),
        ("asterisk", request("OPTIONS * HTTP/1.1"), False),
        ("long method", request("X" * 5000 + " / HTTP/1.1"), False),
        ("NUL in the method", b"G\x00T / HTTP/1.1\r\nHost: x\r\n\r\n", False),
        ("HTTP/0.9", b"GET /\r\n\r\n", False),
        ("HTTP/9.9", b"GET / HTTP/9.9\r\nHost: x\r\n\r\n", False),
        ("HTTP/2 preface", b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n", False),
        ("TLS hello", bytes.fromhex("160301002e0100002a0303") + b"\x00" * 40, False),
        ("binary noise", bytes(range(256)) * 16, False),
        ("half-sent head", b"GET /api/status HTTP/1.1\r\nHost: x\r\nX-Slow: ", True),
        ("request line only", b"GET /api/status HTTP/1.1", True),
        ("nothing at all", b"", True),
        (
            "50 pipelined requests",
            request(get, auth=True) * 49 + request(get, "Connection: close", auth=True),
            False,
        ),
        (
            "sim fault without the controller key",
            request(
                "POST /api/sim/fault HTTP/1.1",
                json_ct,
                "Content-Length: 40",
                body=b'{"kind": "host_stall", "duration_s": 9}',
                auth=True,
            ),
            False,
        ),
        (
            "sim clear without the controller key",
            request("DELETE /api/sim/fault HTTP/1.1", auth=True),
            False,
        ),
    ]


async def send(port: int, data: bytes, hang_up: bool) -> bytes:
    reader, writer = await asyncio.open_connection(HOST, port)
    try:
        with contextlib.suppress(ConnectionError):
            writer.write(data)
            await writer.drain()
        if hang_up:
            await asyncio.sleep(0.05)
            return b""
        reply = b""
        with contextlib.suppress(ConnectionError, TimeoutError):
            async with asyncio.timeout(READ_LIMIT_S):
                reply = await reader.read(65536)
                # Asked to close: everything the server says, up to its end.
                while b"Connection: close" in data and (more := await reader.read(65536)):
                    reply += more
        return reply
    finally:
        writer.close()
        with contextlib.suppress(ConnectionError):
            await writer.wait_closed()


def statuses(reply: bytes) -> list[int]:
    # Pipelined answers follow each other's bodies directly, no line break between.
    return [int(code) for code in re.findall(rb"HTTP/1\.[01] (\d{3}) ", reply)]


async def test_a_hostile_corpus_gets_no_5xx_no_traceback_and_a_bounded_log(
    served: Served,
) -> None:
    corpus = cases()
    assert len(corpus) >= 60
    async with ClientSession() as session:
        # A GUI holds control, as during a press: the other callers are view only.
        ws = await session.ws_connect(
            f"http://{HOST}:{served.port}/ws", protocols=("wheelarm", ws_token_protocol(TOKEN))
        )
        hello = await ws.receive_json()
        assert hello["controller"] is True
        growth: dict[str, int] = {}
        answered: dict[str, list[int]] = {}
        for name, data, hang_up in corpus:
            before = len(served.log.getvalue())
            reply = await send(served.port, data, hang_up)
            await asyncio.sleep(0.02)  # the server's side of a hang-up runs on later loop turns
            growth[name] = len(served.log.getvalue()) - before
            answered[name] = statuses(reply)
        await ws.close()
    log = served.log.getvalue()
    server_errors = {n: s for n, s in answered.items() if any(code >= 500 for code in s)}
    assert not server_errors, server_errors
    assert "Traceback" not in log, log[-4000:]
    for form in {TOKEN, B64_TOKEN, urllib.parse.quote(TOKEN, safe=""), ws_token_protocol(TOKEN)}:
        assert form not in log, form
    worst = max(growth, key=lambda n: growth[n])
    print(f"{len(corpus)} cases, log {len(log)} bytes, worst {worst!r}: {growth[worst]} bytes")
    assert growth[worst] <= LOG_BYTES_PER_REQUEST, (worst, growth[worst], log[-3000:])
    assert all(len(line) <= 600 for line in log.splitlines()), max(log.splitlines(), key=len)
    # The JSON shape of the refusals people meet: 404, 405, 413, the controller rule.
    assert answered["unknown path"] == [404]
    assert answered["wrong method"] == [405]
    assert answered["body over the limit"] == [413]
    assert answered["sim fault without the controller key"] == [403]
    assert answered["bearer of bad bytes"] == [400]
    assert answered["static name 300 long"] == [404]
    assert answered["50 pipelined requests"] == [200] * 50


async def test_404_405_413_and_parse_errors_answer_the_api_json(served: Served) -> None:
    for data, status in [
        (request("GET /nope HTTP/1.1", "Connection: close"), 404),
        (request("DELETE /api/status HTTP/1.1", "Connection: close", auth=True), 405),
        (
            request(
                "POST /api/jog HTTP/1.1",
                "Content-Type: application/json",
                "Content-Length: 20000",
                "Connection: close",
                body=b"{" + b" " * 19998 + b"}",
                auth=True,
            ),
            413,
        ),
        (b"GET / HTTP/1.1\r\nHost: x\r\nX(J): a\r\n\r\n", 400),
    ]:
        reply = await send(served.port, data, hang_up=False)
        head, _, body = reply.partition(b"\r\n\r\n")
        assert statuses(head) == [status], reply[:300]
        assert b"application/json" in head, head
        assert body.startswith(b'{"error": "'), body[:200]


def test_the_pi_caps_the_journal_that_keeps_the_log_and_rotates_it() -> None:
    # On the Pi the app's lines go to the journal (the unit's stdout): its size is capped.
    deploy = Path(__file__).resolve().parents[2] / "deploy"
    conf = dict(
        line.split("=", 1)
        for line in (deploy / "journald-wheelarm.conf").read_text().splitlines()
        if "=" in line and not line.startswith("#")
    )
    megabytes = {key: int(value.rstrip("M")) for key, value in conf.items() if value.endswith("M")}
    assert 0 < megabytes["SystemMaxFileSize"] < megabytes["SystemMaxUse"] <= 256  # rotates
    assert 0 < megabytes["RuntimeMaxUse"] <= 64
    install = (deploy / "install-pi.sh").read_text()
    assert 'deploy/journald-wheelarm.conf" /etc/systemd/journald.conf.d/' in install
    unit = (deploy / "wheelarm.service").read_text()
    assert "LogRateLimitIntervalSec=" in unit and "LogRateLimitBurst=" in unit
    assert "StandardOutput=file" not in unit  # no file of its own, outside the journal's cap
