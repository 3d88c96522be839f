"""The PX4 SITL port plan, whether a port is free, and who holds a busy one.

Ports of instance ``i`` (docs/ARCHITECTURE.md section 4; PX4
``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``: ``udp_offboard_port_local
= 14580 + px4_instance``, ``udp_offboard_port_remote = 14540 + px4_instance``,
``udp_gcs_port_local = 18570 + px4_instance``, remote 14550; the simulator
interface ``simulator_tcp_port = 4560 + px4_instance``):

==========  =====  ==========  ==============================================
name        proto  port        bound by
==========  =====  ==========  ==============================================
companion   udp    14540 + i   the client (companion, MAVSDK, a test) listening
offboard    udp    14580 + i   the vehicle (its offboard-API link)
gcs         udp    18570 + i   the vehicle (its GCS link; it sends to 14550)
simulator   tcp    4560 + i    PX4's simulator interface (issue 15)
==========  =====  ==========  ==============================================

The plan *overlaps between instances*: ``14540 + (i + 40) == 14580 + i``, so
the client of instance ``i + 40`` listens on the vehicle port of instance ``i``.
An allocator that checks only an instance's own ports can hand out ``i + 40``
while the vehicle of ``i`` is starting (or being restarted) and not yet bound:
the vehicle then fails with "Address already in use". :mod:`geopid.sitl.instances`
locks every port, so two leases never share one. 14550 (the GCS port a ground
station such as QGroundControl listens on, where every vehicle's GCS link sends)
is the client port of instance 10: that instance is never handed out.

:func:`port_holders` reads ``/proc/net/{udp,udp6,tcp,tcp6}`` and ``/proc/*/fd``
(Linux) to name the process holding a port; :func:`describe_busy` turns it
into the sentence the launcher puts in its error when a vehicle cannot bind.
"""

from __future__ import annotations

import os
import socket
import subprocess
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

MAX_INSTANCE = 250  # sim-bridge and companion accept --instance 0..249
CLIENT_BASE = 14540
OFFBOARD_BASE = 14580
GCS_LOCAL_BASE = 18570
GCS_REMOTE_PORT = 14550
SIMULATOR_BASE = 4560
# Never handed out as a port of a lease: a ground station listens there (module docstring).
RESERVED_PORTS = frozenset({("udp", GCS_REMOTE_PORT)})

Port = tuple[str, int]  # (protocol "udp" | "tcp", port number)


def instance_ports(instance: int) -> dict[str, Port]:
    """The local ports instance ``i`` uses: name -> (protocol, port) (module docstring)."""
    i = int(instance)
    return {
        "companion": ("udp", CLIENT_BASE + i),
        "offboard": ("udp", OFFBOARD_BASE + i),
        "gcs": ("udp", GCS_LOCAL_BASE + i),
        "simulator": ("tcp", SIMULATOR_BASE + i),
    }


def vehicle_ports(instance: int) -> tuple[Port, Port]:
    """The two UDP ports the vehicle (``sim-bridge``) binds: offboard link, GCS link."""
    p = instance_ports(instance)
    return p["offboard"], p["gcs"]


def sitl_port(proto: str, port: int) -> bool:
    """Whether ``port`` is a port of some instance 0..MAX_INSTANCE-1 (or the GCS port 14550)."""
    if proto == "tcp":
        return SIMULATOR_BASE <= port < SIMULATOR_BASE + MAX_INSTANCE
    return CLIENT_BASE <= port < OFFBOARD_BASE + MAX_INSTANCE or GCS_LOCAL_BASE <= port < GCS_LOCAL_BASE + MAX_INSTANCE


def port_free(proto: str, port: int, host: str = "0.0.0.0") -> bool:
    """Whether ``proto`` port ``port`` can be bound on ``host`` right now.

    Bound without ``SO_REUSEADDR`` on the wildcard address by default, so any
    socket on that port (any local address, with or without ``SO_REUSEADDR``)
    makes it busy.
    """
    kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
    try:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind((host, port))
        return True
    except OSError:
        return False


def instance_free(instance: int) -> bool:
    """All four ports of ``instance`` can be bound now (no lease is looked at: :mod:`geopid.sitl.instances`)."""
    return all(port_free(proto, port) for proto, port in instance_ports(instance).values())


def ephemeral_udp_socket(host: str = "127.0.0.1") -> socket.socket:
    """A UDP socket bound to a kernel-chosen port on ``host`` that is not a SITL port.

    The kernel picks from ``net.ipv4.ip_local_port_range`` (32768-60999 by
    default, above every SITL port); where that range was widened, a port the
    kernel gives us could be a vehicle's, so such a port is kept aside and
    another one drawn.
    """
    rejected: list[socket.socket] = []
    try:
        for _ in range(64):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            if not sitl_port("udp", s.getsockname()[1]):
                return s
            rejected.append(s)
        raise OSError("the kernel keeps handing out SITL ports as ephemeral ports (ip_local_port_range)")
    finally:
        for r in rejected:
            r.close()


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` free now and outside the SITL port plan (for a listener started next)."""
    with ephemeral_udp_socket(host) as s:
        return int(s.getsockname()[1])


# -- who holds a port ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Holder:
    """A socket bound to a port, and the process holding it (if this user can see it).

    Attributes:
        proto: ``"udp"`` or ``"tcp"``. local: ``address:port`` it is bound to.
        state: TCP state name (``LISTEN``, ``TIME_WAIT``, ...), ``""`` for UDP.
        uid: owner of the socket (from ``/proc/net``). inode: socket inode.
        pid: process holding it, None if not visible (another user's, or gone).
        cmdline: that process's command line (``""`` if unknown).
    """

    proto: str
    local: str
    state: str
    uid: int
    inode: int
    pid: int | None = None
    cmdline: str = ""

    def __str__(self) -> str:
        what = f"{self.proto} {self.local}" + (f" ({self.state})" if self.state else "")
        if self.pid is not None:
            return f"{what} is held by pid {self.pid} ({self.cmdline or '?'}), uid {self.uid}"
        if self.inode == 0:
            return f"{what} is held by no process (a closing TCP socket), uid {self.uid}"
        return f"{what} is held by a process this user cannot see (uid {self.uid}, socket inode {self.inode})"


_TCP_STATES = {
    "01": "ESTABLISHED",
    "02": "SYN_SENT",
    "03": "SYN_RECV",
    "04": "FIN_WAIT1",
    "05": "FIN_WAIT2",
    "06": "TIME_WAIT",
    "07": "CLOSE",
    "08": "CLOSE_WAIT",
    "09": "LAST_ACK",
    "0A": "LISTEN",
    "0B": "CLOSING",
}


def _address(hex_addr: str) -> str:
    """``/proc/net`` hex ``ADDR:PORT`` (address in host byte order, little-endian here) -> ``a.b.c.d:port``."""
    addr, port = hex_addr.split(":")
    raw = bytes.fromhex(addr)
    if len(raw) == 4:
        host = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:  # four 32-bit words, each in host order
        host = "[" + socket.inet_ntop(socket.AF_INET6, b"".join(raw[k : k + 4][::-1] for k in range(0, 16, 4))) + "]"
    return f"{host}:{int(port, 16)}"


def _proc_net(proto: str, port: int) -> list[Holder]:
    found = []
    for table in (proto, proto + "6"):
        try:
            lines = Path(f"/proc/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) < 10 or int(f[1].rsplit(":", 1)[1], 16) != port:
                continue
            state = _TCP_STATES.get(f[3], f[3]) if proto == "tcp" else ""
            found.append(Holder(proto, _address(f[1]), state, int(f[7]), int(f[9])))
    return found


def _sockets_of(pid: int | str) -> set[int]:
    """Socket inodes among the open files of process ``pid`` (empty if not visible)."""
    out: set[int] = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return out
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            out.add(int(link[8:-1]))
    return out


def _cmdline(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return ""
    return raw.replace(b"\0", b" ").decode(errors="replace").strip()


def _pids() -> Iterator[int]:
    try:
        names = os.listdir("/proc")
    except OSError:
        return
    for name in names:
        if name.isdigit():
            yield int(name)


def port_holders(proto: str, port: int) -> list[Holder]:
    """Every socket on ``proto`` port ``port`` and the process holding each (Linux ``/proc``; else ``[]``)."""
    socks = _proc_net(proto, port)
    if not socks:
        return []
    wanted = {h.inode: h for h in socks if h.inode}
    owners: dict[int, int] = {}
    if wanted:
        for pid in _pids():
            for inode in _sockets_of(pid) & wanted.keys():
                owners.setdefault(inode, pid)
            if len(owners) == len(wanted):
                break
    out = []
    for h in socks:
        owner = owners.get(h.inode)
        out.append(Holder(h.proto, h.local, h.state, h.uid, h.inode, owner, _cmdline(owner) if owner else ""))
    return out


def held_by(pid: int, proto: str, port: int) -> bool:
    """Whether process ``pid`` holds a socket on ``proto`` port ``port`` (Linux ``/proc``)."""
    inodes = {h.inode for h in _proc_net(proto, port) if h.inode}
    return bool(inodes & _sockets_of(pid))


def _ss(proto: str, port: int) -> list[str]:
    """Fallback without ``/proc``: the ``ss`` lines of sockets on ``port``."""
    try:
        out = subprocess.run(
            ["ss", "-uanp" if proto == "udp" else "-tanp"], capture_output=True, text=True, timeout=5
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [" ".join(ln.split()) for ln in out.splitlines() if f":{port} " in ln]


def describe_busy(ports: Iterable[Port]) -> str:
    """One line per busy port among ``ports``, naming what holds it; ``""`` when all are free."""
    lines = []
    for proto, port in ports:
        holders = port_holders(proto, port)
        if holders:
            lines += [str(h) for h in holders]
        elif not port_free(proto, port):
            seen = _ss(proto, port)
            lines.append(f"{proto} port {port} is busy" + (f": {'; '.join(seen)}" if seen else " (holder unknown)"))
    return "\n".join(lines)
