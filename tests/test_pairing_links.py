"""The links and QR Code ``wheelarm run`` prints: the LAN address first, found from interfaces."""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import sys
import urllib.parse
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from wheelarm.bench.realtime import ChildProcess
from wheelarm.cli import _listen
from wheelarm.host_addresses import HostAddress
from wheelarm.web import pairing_links
from wheelarm.web.pairing_links import pairing_links as links_for
from wheelarm.web.pairing_qr import pairing_qr, terminal_qr

REPO = Path(__file__).resolve().parents[1]
MODULE_PX = 8
START_LIMIT_S = 120.0  # wall time for the app to import, start its drivers and listen
QR_LIMIT_S = 30.0  # wall time from the serving line to the end of the QR Code
HOSTNAME = "wheelarm-pi"
LAN = "192.168.1.37"
# A Raspberry Pi on a home Wi-Fi with Docker installed: what the interfaces say.
FAKE_INTERFACES = [
    HostAddress("lo", ipaddress.ip_address("127.0.0.1")),
    HostAddress("docker0", ipaddress.ip_address("172.17.0.1")),
    HostAddress("wlan0", ipaddress.ip_address(LAN)),
    HostAddress("lo", ipaddress.ip_address("::1")),
    HostAddress("wlan0", ipaddress.ip_address("2001:db8:1::37")),
    HostAddress("wlan0", ipaddress.ip_address("fe80::1")),
]
QR_HEADER = re.compile(r"The QR code opens (\S+) with the token")
BLANK = re.compile(r"^\s*$")
FAKE_PAIRS = [(a.interface, str(a.ip)) for a in FAKE_INTERFACES]
# Run in the child: Debian's hostname resolution (127.0.1.1) and the fake interfaces.
CHILD = f"""
import ipaddress, socket, sys
from wheelarm.cli import _listen
from wheelarm.host_addresses import HostAddress
from wheelarm.web import pairing_links
real_getaddrinfo = socket.getaddrinfo
def getaddrinfo(host, *args, **kwargs):
    if host == {HOSTNAME!r}:
        return [(socket.AF_INET, socket.SOCK_STREAM, 6, "", ("127.0.1.1", 0))]
    return real_getaddrinfo(host, *args, **kwargs)
socket.getaddrinfo = getaddrinfo
socket.gethostname = lambda: {HOSTNAME!r}
fake = [HostAddress(n, ipaddress.ip_address(a)) for n, a in {FAKE_PAIRS!r}]
pairing_links.interface_addresses = lambda: fake
from wheelarm.cli import main
sys.exit(main(sys.argv[1:]))
"""


def decode(light: np.ndarray) -> str:
    """The text of a QR Code given as light modules (quiet zone included), as a phone sees it."""
    image = np.kron(light, np.ones((MODULE_PX, MODULE_PX))).astype(np.uint8) * 255
    text, _, _ = cv2.QRCodeDetector().detectAndDecode(image)
    if not text:
        # The classic detector misses a few valid codes on false finder candidates.
        text, _, _ = cv2.QRCodeDetectorAruco().detectAndDecode(image)
    return str(text)


def parse_half_blocks(lines: list[str]) -> np.ndarray:
    """Light-module matrix back from the terminal's half-block glyphs."""
    top = {" ": False, "▄": False, "▀": True, "█": True}
    bottom = {" ": False, "▄": True, "▀": False, "█": True}
    rows = []
    for line in lines:
        rows.append([top[c] for c in line])
        rows.append([bottom[c] for c in line])
    return np.array(rows, dtype=np.bool_)


def svg_light_modules(data_uri: str) -> np.ndarray:
    """Light-module matrix of a segno SVG data URI, read from its path of dark runs (each
    ``M x y`` / ``m dx dy`` moves to a run's start at module row y + 0.5, ``hN`` draws N)."""
    svg = urllib.parse.unquote(data_uri.split(",", 1)[1])
    width = re.search(r"width=['\"](\d+)", svg)
    scale = re.search(r"scale\((\d+)\)", svg)
    path = re.search(r"class=['\"]qrline['\"][^>]*?d=['\"]([^'\"]+)", svg)
    assert width and scale and path, svg[:200]
    size = int(width.group(1)) // int(scale.group(1))
    dark = np.zeros((size, size), dtype=np.bool_)
    x = y = 0.0
    for op, args in re.findall(r"([MmHh])([-\d. ]+)", path.group(1)):
        values = [float(v) for v in args.split()]
        if op == "M":
            x, y = values
        elif op == "m":
            x, y = x + values[0], y + values[1]
        else:
            length = values[0] if op == "h" else values[0] - x
            dark[int(y), int(x) : int(x + length)] = True
            x += length
    return ~dark


def pairing_for_the_gui(child_port: int, token: str) -> str:
    """``GET /api/pairing`` of the app on ``child_port``: its code's text, checked against its
    link."""
    req = urllib.request.Request(
        f"http://127.0.0.1:{child_port}/api/pairing",
        headers={"Authorization": f"Bearer {token}"},
    )
    with urllib.request.urlopen(req, timeout=10) as resp:
        body = json.loads(resp.read())
    text = decode(svg_light_modules(body["qr"]))
    assert text == body["link"]
    return text


def test_run_prints_the_lan_address_and_its_qr_code_where_the_hostname_is_loopback() -> None:
    cmd = [sys.executable, "-c", CHILD, "run", "--host", "0.0.0.0", "--port", "0"]
    child = ChildProcess(cmd, cwd=REPO)
    try:
        port = child.wait_for(re.compile(r"serving on port (\d+)"), START_LIMIT_S, "run").group(1)
        qr_url = child.wait_for(QR_HEADER, QR_LIMIT_S, "the QR code").group(1)
        child.wait_for(BLANK, QR_LIMIT_S, "the end of the QR code")
        token_now = re.findall(r"#token=(\S+)", "".join(child.lines))[0]
        gui_link = pairing_for_the_gui(child_port=int(port), token=token_now)
    finally:
        child.stop()
    out = "".join(child.lines)
    links = re.findall(r"^  (http://\S+)", out, re.MULTILINE)
    token = links[0].split("#token=")[1]
    assert links[0] == f"http://{LAN}:{port}/#token={token}"
    assert qr_url == f"http://{LAN}:{port}/"
    assert f"http://{HOSTNAME}.local:{port}/#token={token}" in links
    assert "127.0.1.1" not in out
    # Listening on 0.0.0.0 answers IPv4 only: an IPv6 link would not open.
    assert "2001:db8" not in out and "fe80" not in out
    start = next(i for i, line in enumerate(child.lines) if QR_HEADER.search(line)) + 1
    end = next(i for i in range(start, len(child.lines)) if BLANK.match(child.lines[i]))
    light = parse_half_blocks([line.rstrip("\n") for line in child.lines[start:end]])
    assert decode(light) == links[0]
    # The GUI's "Pair another phone" shows the same link, as an image that decodes to it.
    assert gui_link == links[0]


def test_the_private_lan_address_comes_first_and_loopback_never(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(socket, "gethostname", lambda: HOSTNAME)
    links = links_for("0.0.0.0", 8080, {4}, "tok", FAKE_INTERFACES)
    assert links.lines == [
        f"  http://{LAN}:8080/#token=tok  (wlan0)",
        "  http://172.17.0.1:8080/#token=tok  (docker0)",
        f"  http://{HOSTNAME}.local:8080/#token=tok  (if the phone resolves .local names)",
        "  http://127.0.0.1:8080/#token=tok  (this machine only)",
    ]
    assert links.qr_url == f"http://{LAN}:8080/#token=tok"


def test_an_ipv6_socket_lists_ipv6_addresses_in_brackets_but_not_link_local_ones(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(socket, "gethostname", lambda: f"{HOSTNAME}.lan")
    links = links_for("::", 8080, {4, 6}, None, FAKE_INTERFACES)
    urls = [line.split()[0] for line in links.lines]
    assert urls == [
        f"http://{LAN}:8080/",
        "http://[2001:db8:1::37]:8080/",
        "http://172.17.0.1:8080/",
        f"http://{HOSTNAME}.local:8080/",
        "http://127.0.0.1:8080/",
    ]
    only_v6 = links_for("::", 8080, {6}, None, FAKE_INTERFACES)
    assert only_v6.qr_url == "http://[2001:db8:1::37]:8080/"
    assert only_v6.lines[-1].split()[0] == "http://[::1]:8080/"


def test_no_network_says_so_and_the_qr_code_holds_the_local_name(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(socket, "gethostname", lambda: HOSTNAME)
    links = links_for("0.0.0.0", 8080, {4}, "tok", FAKE_INTERFACES[:1])
    assert "no network address found" in links.lines[0]
    assert links.qr_url == f"http://{HOSTNAME}.local:8080/#token=tok"


def test_a_named_host_is_the_only_link_and_loopback_gets_no_qr_code() -> None:
    assert links_for("192.168.1.5", 80, {4}, "t", FAKE_INTERFACES).lines == [
        "  http://192.168.1.5:80/#token=t"
    ]
    assert links_for("192.168.1.5", 80, {4}, "t", []).qr_url == "http://192.168.1.5:80/#token=t"
    assert links_for("127.0.0.1", 80, {4}, "t", []).qr_url is None
    assert links_for("::1", 80, {6}, "t", []).lines == ["  http://[::1]:80/#token=t"]


def test_served_versions_follow_the_socket() -> None:
    with socket.create_server(("127.0.0.1", 0)) as v4:
        assert pairing_links.served_versions(v4) == {4}
    if not socket.has_dualstack_ipv6():
        pytest.skip("this machine has no IPv6")
    with socket.create_server(("::1", 0), family=socket.AF_INET6) as v6:
        assert pairing_links.served_versions(v6) == {6}  # create_server sets IPV6_V6ONLY
    with socket.create_server(("::", 0), family=socket.AF_INET6, dualstack_ipv6=True) as dual:
        assert pairing_links.served_versions(dual) == {4, 6}


def test_run_on_every_address_answers_ipv4_and_ipv6() -> None:
    if not socket.has_dualstack_ipv6():
        pytest.skip("this machine has no IPv6")
    with _listen("::", 0) as sock:
        assert pairing_links.served_versions(sock) == {4, 6}
        port = sock.getsockname()[1]
        for address in ("127.0.0.1", "::1"):
            with socket.create_connection((address, port), timeout=5):
                pass


@pytest.mark.parametrize(
    "url",
    [f"http://{LAN}:8080/#token=AbC123xyz_-", "http://[2001:db8:1::37]:65535/#token=" + "x" * 40],
)
def test_the_terminal_qr_code_decodes_to_the_url(url: str) -> None:
    lines = terminal_qr(url).rstrip("\n").split("\n")
    light = parse_half_blocks(lines)
    size = pairing_qr(url).symbol_size()[0]  # modules plus the 4-module quiet zone
    assert all(len(line) == size for line in lines)
    assert not light[size:].any()  # the padding half row under an odd size is dark
    assert decode(light[:size]) == url


def test_a_token_too_long_for_any_qr_code_draws_none() -> None:
    assert terminal_qr("http://a/#token=" + "x" * 3000) == ""


def test_the_qr_code_is_a_full_qr_code_at_level_m_or_better() -> None:
    code = pairing_qr("http://10.0.0.2:8080/")
    assert not code.is_micro
    assert code.error in ("M", "Q", "H")
