"""The one SITL instance allocator: leases whose ports no other lease shares, across processes.

A lease of instance ``i`` holds an exclusive ``flock`` on one lock file *per
port* of the instance (:func:`geopid.sitl.ports.instance_ports`: UDP 14540+i,
14580+i, 18570+i, TCP 4560+i), in a directory every process on the machine
shares (``$GEOPID_SITL_LOCK_DIR``, default ``<tmp>/geopid-sitl-ports``). Because
the lock is per port, the overlap of the port plan (``14540 + (i + 40) ==
14580 + i``) is covered: instances ``i`` and ``i + 40`` share the lock file of
that port, so they are never leased at the same time. After the locks, each
port is checked bindable on the wildcard address (for programs that take no
lease: a MAVSDK or QGroundControl listening, a vehicle started by hand).

Why locks and not only port checks: a port check cannot see an instance that
was handed out but whose vehicle is still starting (an interpreter start, about
a second on a loaded machine) or is being restarted after a kill. Another
process's check passes in that window, it starts a vehicle there (same
instance) or a client on ``14540 + (i + 40)``, and the vehicle that binds second
fails with "Address already in use" (the failure this module exists for;
``tests/geopid/sitl/test_instances.py`` reproduces it with the port-check-only
allocation and shows a lease prevents it).

A lease lives as long as its holder keeps it (the kernel drops the locks when
the process dies, so a crashed test leaves nothing behind); the lock files stay
(removing a locked file races with the next locker), one empty file per port.
Children do not inherit the lock descriptors (``os.open`` is non-inheritable),
so a vehicle that outlives its lease holds no lock.
"""

from __future__ import annotations

import errno
import fcntl
import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from geopid.sitl.ports import MAX_INSTANCE, RESERVED_PORTS, Port, describe_busy, instance_ports, port_free


def lock_dir() -> Path:
    """Where the port lock files live (module docstring); created on first use."""
    env = os.environ.get("GEOPID_SITL_LOCK_DIR", "")
    if env not in _LOCK_DIRS:
        _LOCK_DIRS[env] = _make_lock_dir(Path(env) if env else Path(tempfile.gettempdir()) / "geopid-sitl-ports")
    return _LOCK_DIRS[env]


_LOCK_DIRS: dict[str, Path] = {}


def _make_lock_dir(d: Path) -> Path:
    try:
        d.mkdir(exist_ok=True)
        if d.stat().st_uid == os.getuid():
            os.chmod(d, 0o1777)  # every user's leases meet here (ports are machine-wide)
    except PermissionError:
        pass
    if not os.access(d, os.W_OK):  # made by another user without write access for us: one of our own
        d = Path(tempfile.gettempdir()) / f"geopid-sitl-ports-{os.getuid()}"
        d.mkdir(exist_ok=True)
    return d


def _lock(path: Path) -> int | None:
    """An fd holding an exclusive flock on ``path``, or None if someone else holds it."""
    fd = os.open(path, os.O_CREAT | os.O_RDONLY, 0o666)  # flock needs no write access: any user locks it
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise
    return fd


def lock_path(port: Port) -> Path:
    proto, number = port
    return lock_dir() / f"{proto}-{number}.lock"


class InstanceLease:
    """Instance ``instance``, its ports locked for this process until :meth:`release`.

    Use as a context manager, or call :meth:`release`. ``ports`` lists every
    (protocol, port) the lease holds.
    """

    def __init__(self, instance: int, fds: dict[Port, int]) -> None:
        self.instance = int(instance)
        self._fds = fds
        self.ports: tuple[Port, ...] = tuple(fds)

    @property
    def held(self) -> bool:
        return bool(self._fds)

    def release(self) -> None:
        """Give the ports back (idempotent)."""
        fds, self._fds = self._fds, {}
        for fd in fds.values():
            try:
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)

    def __enter__(self) -> InstanceLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"InstanceLease({self.instance}, held={self.held})"


def try_lease(instance: int, check_ports: bool = True) -> InstanceLease | None:
    """Lease ``instance`` if none of its ports is leased by anyone (and, ``check_ports``, all bind now).

    None if a port is locked by another lease, reserved (14550), or busy.
    """
    ports = list(instance_ports(instance).values())
    if any(p in RESERVED_PORTS for p in ports):
        return None
    fds: dict[Port, int] = {}
    try:
        for p in sorted(ports):
            fd = _lock(lock_path(p))
            if fd is None:
                return None
            fds[p] = fd
        if check_ports and not all(port_free(proto, port) for proto, port in ports):
            return None
        lease, fds = InstanceLease(instance, fds), {}
        return lease
    finally:
        for fd in fds.values():  # not leased: give back what was locked
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


def leased(instance: int) -> bool:
    """Whether some process holds a lease sharing a port with ``instance`` (probes the locks, keeps none)."""
    lease = try_lease(instance, check_ports=False)
    if lease is None:
        return True
    lease.release()
    return False


def allocate(start: int = 0, stop: int = MAX_INSTANCE, first: int | None = None, wait: float = 1.5) -> InstanceLease:
    """Lease the first available instance in ``[start, stop)``, searching from ``first`` (wrapping).

    ``first`` spreads parallel users over the range (fewer lock collisions);
    ``wait`` s: how long to keep trying when none is available now (the ports of
    a vehicle just stopped may still be closing). RuntimeError if none.
    """
    start, stop = int(start), int(stop)
    if not 0 <= start < stop <= MAX_INSTANCE:
        raise ValueError(f"instance range {start}..{stop - 1} outside 0..{MAX_INSTANCE - 1}")
    n = stop - start
    k0 = 0 if first is None else (int(first) - start) % n
    deadline = time.monotonic() + wait
    while True:
        for k in range(n):
            lease = try_lease(start + (k0 + k) % n)
            if lease is not None:
                return lease
        if time.monotonic() >= deadline:
            break
        time.sleep(0.25)
    raise RuntimeError(
        f"no free SITL instance in {start}..{stop - 1}: every one shares a port with another lease "
        f"(lock files in {lock_dir()}) or has a busy port (14540+i, 14580+i, 18570+i, tcp 4560+i)"
    )


@contextmanager
def reserve(start: int = 0, stop: int = MAX_INSTANCE, first: int | None = None) -> Iterator[int]:
    """``with reserve(lo, hi) as i:`` an instance leased for the block (:func:`allocate`)."""
    lease = allocate(start, stop, first)
    try:
        yield lease.instance
    finally:
        lease.release()


def find_free_instance(start: int = 0, stop: int = MAX_INSTANCE) -> int:
    """The first instance in ``[start, stop)`` with all ports free and no port leased; RuntimeError if none.

    For a caller that cannot keep a lease for the vehicle's life; one that can
    should hold :func:`allocate`'s lease instead (this check leaves the window
    the module docstring describes).
    """
    for i in range(int(start), int(stop)):
        lease = try_lease(i)
        if lease is not None:
            lease.release()
            return i
    raise RuntimeError(f"no free SITL instance in {start}..{stop - 1} (ports 14540+i, 14580+i, 18570+i, 4560+i)")


def describe_instance(instance: int) -> str:
    """What holds the busy ports of ``instance`` (``""`` if none is busy)."""
    return describe_busy(instance_ports(instance).values())
