"""Two emulated hosts on one machine: network namespaces joined by a veth pair (Linux, root).

Used by ``tests/test_multi_host.py`` to run DDS between "machines" over a real (virtual) link:

- :func:`unavailable_reason` -- why namespaces cannot be used here (not Linux, not root, no
  ``ip``, ``ip netns add`` refused), or None.
- :class:`HostPair` -- context manager that creates two namespaces ``empmh<pid><tag>a`` and
  ``...b`` (unique per process and pair), a veth pair ``veth-a`` / ``veth-b`` with
  ``10.213.14.1/24`` and ``.2/24`` (the /24 exists only inside the two namespaces: there is no
  other route, so nothing can reach an address outside them), brings ``lo`` and the veth up and
  waits until both ends are operationally up. ``multicast=False`` sets
  ``net.ipv4.igmp_max_memberships = 0`` inside both namespaces: no socket can join a group, so
  multicast discovery is impossible (a network that blocks multicast) and DDS must be told its
  peers. On exit -- also after a failed setup, and at interpreter exit -- it kills whatever still
  runs inside the namespaces and deletes them (the veth pair goes with them).
- :func:`remove_stale` -- deletes ``empmh<pid>*`` namespaces whose process is gone (a run
  killed with SIGKILL cannot clean up after itself).

Wait for the link before starting DDS processes: Fast DDS lists the usable interfaces when a
participant is created, and one created while the veth is still without carrier never uses
it (it then announces only loopback locators and nothing matches across the link).
"""

from __future__ import annotations

import atexit
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence

__all__ = ["NS_PREFIX", "SUBNET", "unavailable_reason", "HostPair", "remove_stale"]

NS_PREFIX = "empmh"
SUBNET = "10.213.14"  # a private /24 that only exists inside the namespaces we create
_STALE_RE = re.compile(rf"^{NS_PREFIX}(\d+)")


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=10)


def unavailable_reason() -> str | None:
    """None if network namespaces can be created here, else the reason why not."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN); CI runs the tests as root"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    name = f"{NS_PREFIX}{os.getpid()}probe"
    r = _ip("netns", "add", name, check=False)
    if r.returncode != 0:
        return f"`ip netns add` failed: {r.stderr.strip()}"
    _ip("netns", "del", name, check=False)
    return None


def _namespaces() -> list[str]:
    r = _ip("-j", "netns", "list", check=False)
    if r.returncode != 0 or not r.stdout.strip():
        return []
    return [e["name"] for e in json.loads(r.stdout)]


def _kill_inside(ns: str) -> None:
    """SIGKILL every process still running in namespace ``ns`` (only ever one of ours)."""
    r = _ip("netns", "pids", ns, check=False)
    for tok in r.stdout.split():
        try:
            os.kill(int(tok), signal.SIGKILL)
        except (ValueError, ProcessLookupError, PermissionError):
            pass


def _delete(ns: str) -> None:
    _kill_inside(ns)
    _ip("netns", "del", ns, check=False)


def remove_stale() -> list[str]:
    """Delete ``empmh<pid>...`` namespaces whose creating process no longer exists."""
    removed = []
    for ns in _namespaces():
        m = _STALE_RE.match(ns)
        if m is None or int(m.group(1)) == os.getpid():
            continue
        try:
            os.kill(int(m.group(1)), 0)
            continue  # its creator still runs (a concurrent test run): leave it alone
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        _delete(ns)
        removed.append(ns)
    return removed


class HostPair:
    """Two namespaces ("hosts" a and b) joined by a veth pair; see the module docstring.

    Attributes
    ----------
    names : tuple of str
        Namespace names (a, b).
    devs : tuple of str
        The veth end inside each namespace.
    addrs : tuple of str
        IPv4 address of each host on the link.
    """

    def __init__(self, tag: str = "", multicast: bool = True, up_timeout_s: float = 10.0) -> None:
        base = f"{NS_PREFIX}{os.getpid()}{tag}"
        self.names = (f"{base}a", f"{base}b")
        self.devs = ("veth-a", "veth-b")
        self.addrs = (f"{SUBNET}.1", f"{SUBNET}.2")
        self.multicast = multicast
        self.up_timeout_s = up_timeout_s
        self._created = False

    # ------------------------------------------------------------------ lifetime
    def create(self) -> HostPair:
        """Create both namespaces and the link; on any failure, remove what was made."""
        remove_stale()
        atexit.register(self.delete)
        self._created = True
        try:
            a, b = self.names
            for ns in self.names:
                _ip("netns", "add", ns)
            # both ends are created directly inside their namespaces: no interface ever
            # appears in (or is named in) the machine's own namespace
            _ip("link", "add", self.devs[0], "netns", a, "type", "veth",
                "peer", "name", self.devs[1], "netns", b)  # fmt: skip
            for ns, dev, addr in zip(self.names, self.devs, self.addrs, strict=True):
                _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", dev, "up")
                if not self.multicast:
                    self._sysctl(ns, "net.ipv4.igmp_max_memberships", "0")
            self._wait_up()
        except BaseException:
            self.delete()
            raise
        return self

    @staticmethod
    def _sysctl(ns: str, key: str, value: str) -> None:
        path = "/proc/sys/" + key.replace(".", "/")
        subprocess.run(
            ["ip", "netns", "exec", ns, "sh", "-c", f"echo {value} > {path}"],
            check=True, capture_output=True, timeout=10,
        )  # fmt: skip
        got = subprocess.run(
            ["ip", "netns", "exec", ns, "cat", path], check=True, capture_output=True,
            text=True, timeout=10,
        ).stdout.strip()  # fmt: skip
        if got != value:
            raise RuntimeError(f"{ns}: {key} is {got!r}, wanted {value!r}")

    def _wait_up(self) -> None:
        deadline = time.monotonic() + self.up_timeout_s
        while True:
            states = [self.link(i)["operstate"] for i in (0, 1)]
            if states == ["UP", "UP"]:
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f"veth pair not up after {self.up_timeout_s} s: {states}")
            time.sleep(0.05)

    def delete(self) -> None:
        """Kill what still runs inside and delete both namespaces (idempotent)."""
        if not self._created:
            return
        self._created = False
        for ns in self.names:
            _delete(ns)
        atexit.unregister(self.delete)

    def __enter__(self) -> HostPair:
        return self.create()

    def __exit__(self, *exc: object) -> None:
        self.delete()

    # ------------------------------------------------------------------ use
    def exec_prefix(self, host: int) -> list[str]:
        """Command prefix that runs a program inside host ``host`` (0 = a, 1 = b).

        ``ip netns exec`` execs the program (no intermediate process), so signals sent to the
        child's pid reach the program itself.
        """
        return ["ip", "netns", "exec", self.names[host]]

    def link(self, host: int) -> dict:
        """``ip -j -s link`` record of host ``host``'s veth end (``operstate``, ``stats64``)."""
        r = _ip("-j", "-s", "-n", self.names[host], "link", "show", "dev", self.devs[host])
        return json.loads(r.stdout)[0]

    def counters(self, host: int) -> dict[str, int]:
        """Byte / packet counters of host ``host``'s veth end: rx_bytes, tx_bytes, ..."""
        s = self.link(host)["stats64"]
        return {
            "rx_bytes": s["rx"]["bytes"],
            "rx_packets": s["rx"]["packets"],
            "rx_multicast": s["rx"]["multicast"],
            "tx_bytes": s["tx"]["bytes"],
            "tx_packets": s["tx"]["packets"],
        }

    def pids(self, host: int) -> list[int]:
        """Processes currently inside host ``host``."""
        r = _ip("netns", "pids", self.names[host], check=False)
        return [int(t) for t in r.stdout.split()]

    def static_peers(self, hosts: Sequence[int] = (0, 1)) -> str:
        """``ROS_STATIC_PEERS`` value naming the given hosts' addresses (``a;b``)."""
        return ";".join(self.addrs[h] for h in hosts)
