"""The machine's addresses from its interfaces, and which of them a phone is likeliest to reach."""

from __future__ import annotations

import ipaddress

from wheelarm.host_addresses import (
    HostAddress,
    interface_addresses,
    ipv4_addresses,
    parse_if_inet6,
    reachable_addresses,
)

# /proc/net/if_inet6 of a Pi on a Wi-Fi with IPv6: loopback, a global address, a ULA, a
# link-local one, one still in duplicate detection (tentative) and one that failed it.
IF_INET6 = """\
00000000000000000000000000000001 01 80 10 80       lo
20010db8000100000000000000000037 03 40 00 00    wlan0
fd000000000000000000000000000002 03 40 00 80    wlan0
fe800000000000000000000000000001 03 40 20 80    wlan0
20010db8000100000000000000000099 03 40 00 40    wlan0
20010db80001000000000000000000aa 03 40 00 08    wlan0
"""


def addr(interface: str, text: str) -> HostAddress:
    return HostAddress(interface, ipaddress.ip_address(text))


def test_if_inet6_lines_become_addresses_and_unconfirmed_ones_are_left_out() -> None:
    assert parse_if_inet6(IF_INET6 + "garbage line\n") == [
        addr("lo", "::1"),
        addr("wlan0", "2001:db8:1::37"),
        addr("wlan0", "fd00::2"),
        addr("wlan0", "fe80::1"),
    ]


def test_this_machine_has_loopback_on_lo() -> None:
    # The ioctl path against the real kernel: every Linux machine has 127.0.0.1 on lo.
    assert addr("lo", "127.0.0.1") in ipv4_addresses()
    found = interface_addresses()
    assert all(a.interface for a in found)
    assert [a.ip.version for a in found] == sorted(a.ip.version for a in found)  # IPv4 first


def test_lan_first_then_other_ipv4_then_ipv6_then_bridges_and_link_local() -> None:
    addresses = [
        addr("lo", "127.0.0.1"),
        addr("eth0", "169.254.3.4"),
        addr("docker0", "172.17.0.1"),
        addr("virbr0", "192.168.122.1"),
        addr("tailscale0", "100.101.102.103"),
        addr("wlan0", "2001:db8:1::37"),
        addr("wlan0", "10.0.0.8"),
        addr("wlan0", "10.0.0.8"),
        addr("wlan0", "fe80::1"),
        addr("lo", "::1"),
    ]
    assert [str(a.ip) for a in reachable_addresses(addresses, {4, 6})] == [
        "10.0.0.8",
        "100.101.102.103",
        "2001:db8:1::37",
        "169.254.3.4",
        "172.17.0.1",
        "192.168.122.1",
    ]
    assert [str(a.ip) for a in reachable_addresses(addresses, {6})] == ["2001:db8:1::37"]


def test_an_ipv6_address_is_bracketed_for_a_url() -> None:
    assert addr("wlan0", "2001:db8::1").url_host == "[2001:db8::1]"
    assert addr("wlan0", "10.0.0.8").url_host == "10.0.0.8"
