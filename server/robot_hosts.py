"""Which robot controller URLs the main server will call (``DEMOAT_ROBOT_HOSTS``).

Registering a robot makes the API (and the deployment job) send requests, with a bearer token, to
the URL an admin typed, and show what came back; unchecked, that is a way to make the server probe
any host it can reach: the cloud's metadata address (169.254.169.254), services on the internet.
A robot's computer sits beside the robot, on the lab's network or on this machine, so the default
allows loopback and the private networks (RFC 1918, IPv6 unique-local) and nothing else:

    127.0.0.0/8, ::1, 10.0.0.0/8, 172.16.0.0/12, 192.168.0.0/16, fc00::/7, localhost

An entry is an address, a network (CIDR), a host name (``robot1.lab``) or every name under a domain
(``*.lab.example``). A URL is allowed when its host is a listed name, or when it is an address in a
listed network, or a name every address of which (as resolved now) lies in one. A deployment that
wants a robot elsewhere names it, e.g. ``DEMOAT_ROBOT_HOSTS=10.0.0.0/8,arm.example.org``.

Example::

    hosts = RobotHosts.parse(DEFAULT_ROBOT_HOSTS)
    hosts.check("http://192.168.1.20:8765")                  # nothing: a lab address
    hosts.check("http://169.254.169.254/latest/meta-data")   # RobotHostRefused: the server will not call …
"""

from __future__ import annotations

import ipaddress
import re
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from urllib.parse import urlsplit

DEFAULT_ROBOT_HOSTS = (
    "127.0.0.0/8",
    "::1",
    "10.0.0.0/8",
    "172.16.0.0/12",
    "192.168.0.0/16",
    "fc00::/7",
    "localhost",
)
_NAME = re.compile(r"^(\*\.)?([a-z0-9]([a-z0-9-]{0,61}[a-z0-9])?)(\.[a-z0-9]([a-z0-9-]{0,61}[a-z0-9])?)*$")

Network = ipaddress.IPv4Network | ipaddress.IPv6Network


class RobotHostRefused(ValueError):
    """The URL's host is not one the server may call; the message says what to change."""


@dataclass(frozen=True)
class RobotHosts:
    networks: tuple[Network, ...]
    names: tuple[str, ...]  # exact names, and "*.domain" for every name under it
    entries: tuple[str, ...]

    @staticmethod
    @lru_cache(maxsize=8)
    def parse(entries: Iterable[str]) -> RobotHosts:
        """``entries`` as in ``DEMOAT_ROBOT_HOSTS``; a malformed one is a ValueError naming it."""
        entries = tuple(e.strip().lower() for e in entries if e.strip())
        networks, names = [], []
        for e in entries:
            try:
                networks.append(ipaddress.ip_network(e, strict=False))
                continue
            except ValueError:
                pass
            if not _NAME.match(e.rstrip(".")):
                raise ValueError(
                    f"DEMOAT_ROBOT_HOSTS: {e!r} is neither an address, a network (10.0.0.0/8), a host name "
                    "(robot1.lab) nor a domain (*.lab.example)"
                )
            names.append(e.rstrip("."))
        return RobotHosts(tuple(networks), tuple(names), entries)

    def _named(self, host: str) -> bool:
        return any(host == n or (n.startswith("*.") and host.endswith(n[1:])) for n in self.names)

    def _in_networks(self, address: str) -> bool:
        ip = ipaddress.ip_address(address.split("%", 1)[0])  # an IPv6 zone (fe80::1%eth0) is not part of it
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped  # ::ffff:169.254.169.254 is that IPv4 address
        return any(ip.version == n.version and ip in n for n in self.networks)

    def check(self, url: str) -> None:
        """Nothing when the server may call ``url``; RobotHostRefused saying why otherwise."""
        allowed = f"robot URLs may only name hosts in DEMOAT_ROBOT_HOSTS ({', '.join(self.entries) or 'none'})"
        try:
            host = (urlsplit(url).hostname or "").rstrip(".")
        except ValueError:
            host = ""
        if not host:
            raise RobotHostRefused(f"{url!r} names no host; {allowed}")
        if self._named(host):
            return
        try:
            ipaddress.ip_address(host.split("%", 1)[0])
            addresses = [host]
        except ValueError:
            try:
                addresses = sorted({info[4][0] for info in socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)})
            except (OSError, UnicodeError):
                raise RobotHostRefused(f"the robot's host {host!r} does not resolve; {allowed}") from None
        outside = [a for a in addresses if not self._in_networks(a)]
        if outside:
            where = host if outside == [host] else f"{host} ({', '.join(outside)})"
            raise RobotHostRefused(
                f"the server will not call {where}: {allowed}. An admin of this server can add it there."
            )
