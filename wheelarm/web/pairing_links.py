"""The links ``wheelarm run`` prints for the phone, and the QR Code of the one it will reach."""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from wheelarm.host_addresses import HostAddress, interface_addresses, reachable_addresses
from wheelarm.web.pairing_qr import image_qr, terminal_qr

WILDCARD_HOSTS = ("0.0.0.0", "::", "")


@dataclass(frozen=True)
class PairingLinks:
    """What to print: one line per link, and the link the QR Code holds (None: no QR Code)."""

    lines: list[str]
    qr_url: str | None


def served_versions(sock: socket.socket) -> set[int]:
    """The IP versions a listening socket answers: an IPv6 socket takes IPv4 too unless it is
    IPv6-only (``socket.create_server`` makes it so)."""
    if sock.family == socket.AF_INET:
        return {4}
    v6_only = sock.getsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY)
    return {6} if v6_only else {4, 6}


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def pairing_links(
    host: str,
    port: int,
    versions: set[int],
    token: str | None,
    addresses: list[HostAddress],
) -> PairingLinks:
    """The links for a server on ``host``:``port``, the token in the fragment (browsers never
    send it to a server) or none; the QR Code holds the address most likely on the phone's
    network: a private LAN IPv4 address before any other."""
    suffix = f"#token={token}" if token else ""

    def url(name: str) -> str:
        return f"http://{name}:{port}/{suffix}"

    if host not in WILDCARD_HOSTS:
        name = f"[{host}]" if ":" in host else host
        return PairingLinks([f"  {url(name)}"], None if _is_loopback(host) else url(name))
    reachable = reachable_addresses(addresses, versions)
    lines = [f"  {url(a.url_host)}  ({a.interface})" for a in reachable]
    if not reachable:
        lines.append("  (no network address found: is this machine on the Wi-Fi or a cable?)")
    # mDNS (avahi on the Pi) answers for the short hostname; a phone needs it too to resolve it.
    mdns_url = url(f"{socket.gethostname().split('.')[0]}.local")
    lines.append(f"  {mdns_url}  (if the phone resolves .local names)")
    lines.append(f"  {url('127.0.0.1' if 4 in versions else '[::1]')}  (this machine only)")
    qr_url = url(reachable[0].url_host) if reachable else mdns_url
    return PairingLinks(lines, qr_url)


def print_pairing_links(host: str, sock: socket.socket, token: str | None) -> None:
    """Print the links under the ``serving on port`` line, then the QR Code when there is a
    token to pair with and an address a phone can reach."""
    port = sock.getsockname()[1]
    links = pairing_links(host, port, served_versions(sock), token, interface_addresses())
    print(f"wheelarm: serving on port {port}; open on the phone (same Wi-Fi):", flush=True)
    for line in links.lines:
        print(line, flush=True)
    if token is None:
        print("  (pair with the token you set: WHEELARM_TOKEN or web.token)", flush=True)
        return
    if links.qr_url is None:
        return
    qr = terminal_qr(links.qr_url)
    if qr:
        print(f"  The QR code opens {links.qr_url.split('#')[0]} with the token:", flush=True)
        print(qr, flush=True)


def gui_pairing(host: str, sock: socket.socket, token: str) -> dict[str, str] | None:
    """What ``GET /api/pairing`` answers: the link the QR Code holds, with the token, and the
    code as an image; None when no address a phone can reach is served (loopback only)."""
    port = sock.getsockname()[1]
    links = pairing_links(host, port, served_versions(sock), token, interface_addresses())
    if links.qr_url is None:
        return None
    image = image_qr(links.qr_url)
    return None if image is None else {"link": links.qr_url, "qr": image}
