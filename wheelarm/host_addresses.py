"""This machine's IP addresses, read from its network interfaces, the one a phone reaches first."""

from __future__ import annotations

import fcntl
import ipaddress
import socket
import struct
from dataclasses import dataclass
from pathlib import Path

# <linux/sockios.h>: an interface's IPv4 address. The hostname is no guide: Debian and
# Raspberry Pi OS resolve it to 127.0.1.1, which no phone can reach.
SIOCGIFADDR = 0x8915
IFREQ_ADDR_SLICE = slice(20, 24)  # sockaddr_in.sin_addr inside struct ifreq
IF_NAME_MAX_BYTES = 15
IF_INET6_PATH = Path("/proc/net/if_inet6")
# <linux/if_addr.h>: an address still being checked for duplicates, or found a duplicate, is
# not one the machine answers on.
IFA_F_DADFAILED = 0x08
IFA_F_TENTATIVE = 0x40
# Bridges to containers and virtual machines on this machine: no phone is on those networks.
VIRTUAL_PREFIXES = (
    "docker",
    "br-",
    "virbr",
    "veth",
    "lxcbr",
    "lxdbr",
    "cni",
    "podman",
    "vboxnet",
    "vmnet",
    "flannel",
)

IPAddress = ipaddress.IPv4Address | ipaddress.IPv6Address


@dataclass(frozen=True)
class HostAddress:
    """One address of one interface."""

    interface: str
    ip: IPAddress

    @property
    def url_host(self) -> str:
        return f"[{self.ip}]" if self.ip.version == 6 else str(self.ip)


def ipv4_addresses() -> list[HostAddress]:
    """Each interface's IPv4 address, asked of the kernel interface by interface."""
    found: list[HostAddress] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _, name in socket.if_nameindex():
            request = struct.pack("256s", name.encode()[:IF_NAME_MAX_BYTES])
            try:
                reply = fcntl.ioctl(sock.fileno(), SIOCGIFADDR, request)
            except OSError:  # EADDRNOTAVAIL: up or down, this interface has no IPv4 address
                continue
            found.append(HostAddress(name, ipaddress.IPv4Address(reply[IFREQ_ADDR_SLICE])))
    return found


def parse_if_inet6(text: str) -> list[HostAddress]:
    """The usable addresses in /proc/net/if_inet6 text (address, index, prefix, scope, flags,
    name per line)."""
    found: list[HostAddress] = []
    for line in text.splitlines():
        fields = line.split()
        if len(fields) != 6:
            continue
        flags = int(fields[4], 16)
        if flags & (IFA_F_TENTATIVE | IFA_F_DADFAILED):
            continue
        found.append(HostAddress(fields[5], ipaddress.IPv6Address(bytes.fromhex(fields[0]))))
    return found


def ipv6_addresses() -> list[HostAddress]:
    try:
        return parse_if_inet6(IF_INET6_PATH.read_text())
    except OSError:  # IPv6 disabled, or not Linux
        return []


def interface_addresses() -> list[HostAddress]:
    """Every address of every interface, IPv4 first, loopback included."""
    return ipv4_addresses() + ipv6_addresses()


def _rank(address: HostAddress) -> tuple[bool, int]:
    ip = address.ip
    if ip.version == 4 and ip.is_private and not ip.is_link_local:
        kind = 0  # a home or office LAN (10/8, 172.16/12, 192.168/16): where the phone is
    elif ip.version == 4 and not ip.is_link_local:
        kind = 1
    elif ip.version == 6:
        kind = 2
    else:
        kind = 3  # 169.254/16: only a cable straight to the phone
    return address.interface.startswith(VIRTUAL_PREFIXES), kind


def reachable_addresses(addresses: list[HostAddress], versions: set[int]) -> list[HostAddress]:
    """The addresses another device can open, of the given IP versions, the likeliest first.

    Loopback is left out (only this machine), and so are IPv6 link-local ones: a browser
    cannot open an address that needs a zone (``fe80::1%wlan0``)."""
    usable = [
        a
        for a in addresses
        if a.ip.version in versions
        and not (a.ip.is_loopback or a.ip.is_unspecified or a.ip.is_multicast)
        and not (a.ip.version == 6 and a.ip.is_link_local)
    ]
    unique = list(dict.fromkeys(usable))
    return sorted(unique, key=_rank)
