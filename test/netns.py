"""Two hosts on one machine: two network namespaces joined by a veth pair, each process in
them with a /dev/shm of its own (a mount namespace), so nothing is shared but the network.

Needs root and iproute2's ``ip`` and util-linux's ``unshare`` (CI runs as root). Traffic
stays on the pair's two addresses; the namespaces are removed on exit.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass


def unavailable() -> str:
    """Why two hosts cannot be made here ('' if they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    missing = [t for t in ("ip", "unshare", "mount") if shutil.which(t) is None]
    return f"missing {', '.join(missing)}" if missing else ""


@dataclass(frozen=True)
class Host:
    netns: str
    address: str
    peer: str  # the other host's address

    def command(self, argv: list[str]) -> list[str]:
        """``argv`` run inside this host: its network namespace, a /dev/shm of its own."""
        return ["ip", "netns", "exec", self.netns, "unshare", "--mount", "--propagation",
                "private", "sh", "-c", 'mount -t tmpfs tmpfs /dev/shm && exec "$@"', "sh", *argv]

    def env(self, base: dict[str, str]) -> dict[str, str]:
        """Discovery by static peers: the other host's address (docs/architecture.md)."""
        return {**base, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": self.peer}


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@contextlib.contextmanager
def two_hosts(tag: str, subnet: int) -> Iterator[tuple[Host, Host]]:
    """Hosts ``<tag>a`` (10.231.<subnet>.1) and ``<tag>b`` (.2), removed on exit."""
    a, b = f"{tag}a", f"{tag}b"
    for ns in (a, b):
        subprocess.run(["ip", "netns", "delete", ns], capture_output=True, timeout=10)
    net = f"10.231.{subnet}"
    try:
        _ip("netns", "add", a)
        _ip("netns", "add", b)
        _ip("link", "add", f"{a}0", "type", "veth", "peer", "name", f"{b}0")
        for ns, addr in ((a, f"{net}.1"), (b, f"{net}.2")):
            _ip("link", "set", f"{ns}0", "netns", ns)
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", f"{ns}0")
            _ip("-n", ns, "link", "set", f"{ns}0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield Host(a, f"{net}.1", f"{net}.2"), Host(b, f"{net}.2", f"{net}.1")
    finally:
        for ns in (a, b):  # the veth pair goes with its namespaces
            subprocess.run(["ip", "netns", "delete", ns], capture_output=True, timeout=10)
