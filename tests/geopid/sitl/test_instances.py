"""The instance allocator (:mod:`geopid.sitl.instances`) and the port plan (:mod:`geopid.sitl.ports`).

The failure these guard against ("Address already in use" when a vehicle starts
on an instance just checked free): the PX4 port plan overlaps between instances
40 apart (``14540 + (i + 40) == 14580 + i``), and a port check cannot see an
instance that was handed out but whose vehicle has not bound yet. Another
process checking instance ``i + 40`` (or ``i`` itself) then passes, binds a
client there, and the vehicle of ``i`` cannot bind. A lease locks every port of
the instance, so neither can happen between processes that lease.
"""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import time

import pytest

from geopid.sitl.instances import allocate, leased, lock_path, try_lease
from geopid.sitl.ports import (
    MAX_INSTANCE,
    describe_busy,
    ephemeral_udp_socket,
    instance_free,
    instance_ports,
    port_holders,
    sitl_port,
)
from geopid.sitl.processes import VehicleProcess, VehicleStartError


def _ports(i: int) -> set[tuple[str, int]]:
    return set(instance_ports(i).values())


def test_the_port_plan_overlaps_40_apart_and_the_locks_cover_it() -> None:
    """Every pair of instances that shares a port shares that port's lock file (and only then)."""
    assert instance_ports(141)["companion"] == instance_ports(101)["offboard"] == ("udp", 14681)
    for i, j in itertools.combinations(range(MAX_INSTANCE), 2):
        shared = _ports(i) & _ports(j)
        locks = {lock_path(p) for p in _ports(i)} & {lock_path(p) for p in _ports(j)}
        assert bool(shared) == bool(locks) == (abs(i - j) == 40), (i, j, shared)


def test_the_gcs_port_14550_is_never_leased() -> None:
    assert instance_ports(10)["companion"] == ("udp", 14550)
    assert try_lease(10) is None


def test_two_leases_never_share_a_port() -> None:
    leases = [allocate(100) for _ in range(6)]
    try:
        for a, b in itertools.combinations(leases, 2):
            assert not set(a.ports) & set(b.ports), (a, b)
        for lease in leases:  # nor the instances 40 apart, which share a port with it
            for j in (lease.instance - 40, lease.instance + 40):
                if 0 <= j < MAX_INSTANCE:
                    assert try_lease(j) is None, (lease.instance, j)
    finally:
        for lease in leases:
            lease.release()


def test_a_lease_is_exclusive_across_processes_and_given_back_when_its_holder_dies() -> None:
    with allocate(100) as mine:
        i = mine.instance
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import sys, time; from geopid.sitl.instances import try_lease; l = try_lease({i}); "
            "print('held' if l else 'not held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        assert leased(i) and try_lease(i) is None
        j = i + 40 if i + 40 < MAX_INSTANCE else i - 40
        assert try_lease(j) is None  # shares a port (a lock file) with the other process's lease
    finally:
        holder.kill()
        holder.wait(5)
    deadline = time.monotonic() + 5
    while leased(i):  # the kernel dropped the dead holder's locks
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_the_port_check_alone_hands_out_an_overlapping_instance_a_lease_does_not() -> None:
    """The cause, without a vehicle: instance i is handed out, its vehicle not yet bound. A check of
    i + 40's own ports passes (so the old allocators handed it out and its client took 14580 + i);
    a lease of i + 40 is refused."""
    with allocate(100, 200) as lease:
        i = lease.instance
        assert instance_free(i + 40)  # what the check-only allocators saw
        assert try_lease(i + 40) is None  # what the lease sees


def test_a_busy_port_is_reported_with_its_holder() -> None:
    with allocate(100) as lease:
        i = lease.instance
        _, port = instance_ports(i)["offboard"]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))
            holders = port_holders("udp", port)
            assert [h.pid for h in holders] == [os.getpid()], holders
            text = describe_busy([("udp", port)])
            assert f"udp 127.0.0.1:{port} is held by pid {os.getpid()}" in text and "pytest" in text, text
        assert describe_busy([("udp", port)]) == ""


def test_a_vehicle_that_cannot_bind_names_the_holder(tmp_path) -> None:
    """The vehicle's offboard port is another instance's client port (i + 40): the vehicle exits and
    wait_ready says who holds the port (it used to return: the port was busy, if not by the vehicle)."""
    with allocate(100, 200) as lease:
        i = lease.instance
        _, port = instance_ports(i)["offboard"]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
            client.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink's udpin binds
            client.bind(("127.0.0.1", port))
            v = VehicleProcess(i, log_path=tmp_path / "v.log").start()
            try:
                with pytest.raises(VehicleStartError) as err:
                    v.wait_ready(30.0)
            finally:
                v.stop()
    msg = str(err.value)
    assert f"sim-bridge instance {i} exited with code 1" in msg, msg
    assert "Address already in use" in msg, msg
    assert f"udp 127.0.0.1:{port} is held by pid {os.getpid()}" in msg, msg


def test_ephemeral_sockets_are_never_on_a_sitl_port() -> None:
    socks = [ephemeral_udp_socket() for _ in range(20)]
    try:
        assert not any(sitl_port("udp", s.getsockname()[1]) for s in socks)
    finally:
        for s in socks:
            s.close()
