"""Hosts of their own on one machine: Linux network namespaces, each with one address, joined by veth pairs
on a bridge that this module makes, for tests of a cluster that fails the ways real ones do.

Each host sees the machine's file system (the run folders are shared, as on an NFS cluster) but only its
own network: an address from 10.213.N.0/24 on its end of a veth pair, loopback, and no route out of the
subnet (no default route, no address on the bridge, so the machine itself cannot reach them either).
``Hosts.link(name, up)`` unplugs a host's cable: its processes go on running, cut off.

Every name starts with ``PREFIX`` and the owner's PID in hex (interface names are at most 15 characters),
so two test runs at once never share a name, and what a killed test run left (its PID dead) is removed
when the next one starts. ``Hosts.close`` kills every process left in the namespaces, then deletes them,
the veths and the bridge; the test fixtures call it however a test ends.
"""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

PREFIX = "h4t"
NAME = re.compile(rf"^{PREFIX}([0-9a-f]+)x")  # h4t<pid>x, then br, h0, h1, ... (and -<role> for a namespace)


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def why_not() -> str | None:
    """Why this machine cannot make namespaces (not root, no ``ip``), or None where it can."""
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2) on this machine"
    if os.geteuid() != 0:
        return "network namespaces need root"
    return None


def namespaces() -> list[str]:
    return [line.split()[0] for line in ip("netns", "list").stdout.splitlines() if line.strip()]


def links() -> list[str]:
    """The machine's interface names (a veth shows as ``name@peer``: the part before the @)."""
    return [line.split(":", 2)[1].strip().split("@")[0] for line in ip("-o", "link").stdout.splitlines()]


def ours(names: list[str]) -> list[str]:
    return [n for n in names if NAME.match(n)]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def kill_namespace_processes(ns: str, timeout: float = 10) -> None:
    """SIGKILL every process in namespace ``ns`` by its PID, and wait for them to be gone."""
    deadline = time.monotonic() + timeout
    while True:
        pids = [int(p) for p in ip("netns", "pids", ns, check=False).stdout.split()]
        if not pids:
            return
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"processes {pids} in namespace {ns} did not die")
        time.sleep(0.05)


def remove_leftovers() -> None:
    """What a test run that was killed left behind: namespaces, bridges and veths of a PID no longer alive."""
    for names, kind in ((namespaces(), "netns"), (links(), "link")):
        for name in ours(names):
            owner = int(NAME.match(name).group(1), 16)
            if _alive(owner) and owner != os.getpid():
                continue
            if kind == "netns":
                kill_namespace_processes(name)
                ip("netns", "delete", name, check=False)
            else:
                ip("link", "delete", name, check=False)


def free_subnet() -> ipaddress.IPv4Network:
    """A /24 of 10.213.0.0/16 that no address or route of this machine overlaps."""
    taken = [ipaddress.ip_network(word, strict=False) for line in ip("-4", "route", "show", "table", "all").stdout
             .splitlines() for word in line.split()[:1] if re.match(r"^\d+\.\d+\.\d+\.\d+(/\d+)?$", word)]
    taken += [ipaddress.ip_interface(word).network for line in ip("-4", "-o", "addr").stdout.splitlines()
              for word in line.split()[3:4]]
    start = os.getpid() % 200
    for k in range(250):
        net = ipaddress.ip_network(f"10.213.{(start + k) % 250 + 1}.0/24")
        if not any(net.overlaps(t) for t in taken if t.prefixlen > 0):
            return net
    raise RuntimeError("no free /24 in 10.213.0.0/16 on this machine")


def _address(hex_address: str) -> str:
    """An address of /proc/net/tcp or tcp6 (the kernel's words, each in host byte order) as text."""
    raw = bytes.fromhex(hex_address)
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    return str(ipaddress.ip_address(raw))


def listening(pid: int) -> list[tuple[int, str, int]]:
    """(pid, host, port) of every TCP socket listening in process ``pid`` or its descendants, read from their own
    /proc/PID/net (the sockets of the namespace each is in: psutil reads the caller's)."""
    import psutil

    found = []
    for proc in (psutil.Process(pid), *psutil.Process(pid).children(recursive=True)):
        try:
            inodes = {os.readlink(fd.path)[8:-1] for fd in os.scandir(f"/proc/{proc.pid}/fd")
                      if os.readlink(fd.path).startswith("socket:[")}
            for table in ("tcp", "tcp6"):
                for line in Path(f"/proc/{proc.pid}/net/{table}").read_text().splitlines()[1:]:
                    fields = line.split()
                    if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                        host, port = fields[1].split(":")
                        found.append((proc.pid, _address(host), int(port, 16)))
        except (FileNotFoundError, ProcessLookupError, psutil.NoSuchProcess):  # a child that has just exited
            pass
    return found


@dataclass
class Host:
    name: str      # its role in the test: "scheduler", "w0", ...
    ns: str        # its network namespace
    veth: str      # the machine's end of its cable, on the bridge
    address: str   # its one address

    def command(self, *argv: str | Path) -> list[str]:
        """``argv`` run inside this host's network namespace (``ip netns exec`` execs it: the PID is its own)."""
        return ["ip", "netns", "exec", self.ns, *map(str, argv)]

    def listeners(self) -> list[str]:
        """Every TCP listener in this host's namespace, as ``address:port`` (IPv4 and IPv6)."""
        out = subprocess.run(self.command("ss", "-H", "-l", "-t", "-n"), capture_output=True, text=True,
                             check=True, timeout=30).stdout
        return [line.split()[3] for line in out.splitlines() if line.strip()]


class Hosts:
    """A bridge and one namespace per name, each with its address on the bridge's subnet."""

    def __init__(self, names: list[str]):
        remove_leftovers()
        self.tag = f"{PREFIX}{os.getpid():x}x"
        self.bridge = f"{self.tag}br"
        self.subnet = free_subnet()
        self.hosts: dict[str, Host] = {}
        self.processes: list[subprocess.Popen] = []
        try:
            ip("link", "add", self.bridge, "type", "bridge")
            ip("link", "set", self.bridge, "up")
            for i, name in enumerate(names):
                self._add(name, f"{self.tag}h{i}", str(self.subnet.network_address + i + 1))
        except BaseException:
            self.close()
            raise

    def _add(self, name: str, short: str, address: str) -> None:
        ns = f"{short}-{re.sub('[^a-z0-9]', '', name.lower())}"
        ip("netns", "add", ns)
        self.hosts[name] = host = Host(name, ns, short, address)
        ip("link", "add", short, "type", "veth", "peer", "name", "eth0", "netns", ns)
        ip("link", "set", short, "master", self.bridge, "up")
        ip("-n", ns, "addr", "add", f"{address}/{self.subnet.prefixlen}", "dev", "eth0")
        ip("-n", ns, "link", "set", "eth0", "up")
        ip("-n", ns, "link", "set", "lo", "up")

    def __getitem__(self, name: str) -> Host:
        return self.hosts[name]

    def start(self, name: str, argv: list[str | Path], log: Path, **kwargs) -> subprocess.Popen:
        """``argv`` on host ``name``, in a process group of its own, its output appended to ``log``."""
        with open(log, "a") as out:
            proc = subprocess.Popen(self.hosts[name].command(*argv), stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True, **kwargs)
        self.processes.append(proc)
        return proc

    def link(self, name: str, up: bool) -> None:
        """Plug in or pull out host ``name``'s cable (its end on the bridge): its processes keep running."""
        ip("link", "set", self.hosts[name].veth, "up" if up else "down")

    def close(self) -> None:
        """Every process started here and any other left in the namespaces killed, then every namespace, veth
        and the bridge deleted."""
        for proc in self.processes:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for proc in self.processes:
            proc.wait(timeout=30)
        for host in self.hosts.values():
            kill_namespace_processes(host.ns)
            ip("link", "delete", host.veth, check=False)  # both ends: a namespace's own end goes only lazily
            ip("netns", "delete", host.ns, check=False)
        ip("link", "delete", self.bridge, check=False)
        left = ours(namespaces()) + ours(links())
        left = [n for n in left if n.startswith(self.tag)]
        if left:
            raise RuntimeError(f"left behind: {left}")
