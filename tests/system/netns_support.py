"""Hosts of our own for the multi-host test (tests/system/test_netns.py): network namespaces joined
by a bridge, made and removed with iproute2.

Every host is a namespace with one veth interface (``eth0``) whose peer sits on a bridge in
a hub namespace of its own, so nothing is created in the machine's namespace and no route
leads out of the test's subnet: the hub has no uplink, the hosts have no default route
(only the subnet and the multicast range on ``eth0``, for DDS discovery).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass, field

IP = shutil.which("ip")


class NetnsUnavailable(RuntimeError):
    """Namespaces cannot be made here (not root, no iproute2, no CAP_SYS_ADMIN)."""


def _ip(*args: str) -> None:
    r = subprocess.run([IP, *args], capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")


@dataclass
class Hosts:
    """``addresses``: host name -> its IPv4 address; ``netns``: host name -> namespace."""

    hub: str
    netns: dict[str, str] = field(default_factory=dict)
    addresses: dict[str, str] = field(default_factory=dict)

    def exec_prefix(self, host: str) -> list[str]:
        return [IP, "netns", "exec", self.netns[host]]

    def port_packets(self) -> dict[str, int]:
        """Packets through each host's bridge port (rx + tx), read in the hub."""
        out = {}
        for host in self.netns:
            r = subprocess.run([IP, "-n", self.hub, "-s", "-j", "link", "show", f"p-{host}"],
                               capture_output=True, text=True, timeout=30, check=True)
            import json
            st = json.loads(r.stdout)[0]["stats64"]
            out[host] = st["rx"]["packets"] + st["tx"]["packets"]
        return out


def check_available() -> None:
    if IP is None:
        raise NetnsUnavailable("iproute2's `ip` is not installed")
    if os.geteuid() != 0:
        raise NetnsUnavailable("network namespaces need root (CAP_SYS_ADMIN)")


def create(prefix: str, hosts: list[str], subnet: str) -> Hosts:
    """Namespaces ``<prefix>-<host>`` on ``<subnet>.0/24`` (host i gets ``<subnet>.<i+1>``),
    joined by a bridge in ``<prefix>-hub``. On any failure everything made is removed and
    NetnsUnavailable (the first step) or RuntimeError is raised."""
    check_available()
    made = Hosts(hub=f"{prefix}-hub")
    try:
        try:
            _ip("netns", "add", made.hub)
        except RuntimeError as exc:
            raise NetnsUnavailable(str(exc)) from None
        _ip("-n", made.hub, "link", "add", "br0", "type", "bridge")
        _ip("-n", made.hub, "link", "set", "br0", "up")
        for i, host in enumerate(hosts):
            ns, addr = f"{prefix}-{host}", f"{subnet}.{i + 1}"
            _ip("netns", "add", ns)
            made.netns[host], made.addresses[host] = ns, addr
            # both ends made inside the namespaces: nothing appears in the machine's
            _ip("-n", made.hub, "link", "add", f"p-{host}", "type", "veth", "peer", "name",
                "eth0", "netns", ns)
            _ip("-n", made.hub, "link", "set", f"p-{host}", "master", "br0")
            _ip("-n", made.hub, "link", "set", f"p-{host}", "up")
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            # DDS's multicast discovery (SPDP on 239.255.0.1) needs a route; there is no other
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")
    except BaseException:
        remove(made)
        raise
    return made


def remove(hosts: Hosts) -> list[str]:
    """Delete every namespace made (their interfaces go with them); returns the errors."""
    errors = []
    for ns in [*hosts.netns.values(), hosts.hub]:
        r = subprocess.run([IP, "netns", "del", ns], capture_output=True, text=True,
                           timeout=30)
        if r.returncode != 0 and "No such file" not in r.stderr:
            errors.append(f"ip netns del {ns}: {r.stderr.strip()}")
    return errors


def existing(prefix: str) -> list[str]:
    r = subprocess.run([IP, "netns", "list"], capture_output=True, text=True, timeout=30)
    return [ln.split()[0] for ln in r.stdout.splitlines() if ln.startswith(prefix + "-")]
