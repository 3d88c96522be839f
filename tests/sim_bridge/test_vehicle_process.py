"""The vehicle-process helpers of ``tests/helpers/vehicle.py`` (built on :mod:`geopid.sitl`):
instances are exclusive, the process starts and stops, a vehicle that cannot start says why."""

from __future__ import annotations

import os
import socket

import pytest

from geopid.sitl.instances import try_lease
from geopid.sitl.ports import instance_ports
from tests.helpers.vehicle import SimBridge, _udp_free, reserve_instance


def test_reserved_instance_ports_are_free_and_exclusive() -> None:
    with reserve_instance() as a:
        assert all(_udp_free(p) for p in (14540 + a, 14580 + a, 18570 + a))
        assert try_lease(a) is None  # leased: no one else gets it, nor the instances sharing a port
        with reserve_instance() as b:
            assert b != a and not set(instance_ports(a).values()) & set(instance_ports(b).values())


def test_sim_bridge_process_starts_and_stops_cleanly() -> None:
    with reserve_instance() as i:
        with SimBridge("--instance", str(i)) as sb:
            assert f"instance {i} (sysid {i + 1})" in sb.banner
            assert f"127.0.0.1:{14580 + i}" in sb.banner
        assert sb.returncode == 0
        assert "Traceback" not in sb.stderr


def test_a_sim_bridge_that_cannot_bind_names_who_holds_the_port() -> None:
    with reserve_instance() as i, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 14580 + i))
        with pytest.raises(RuntimeError, match=f"udp 127.0.0.1:{14580 + i} is held by pid {os.getpid()}"):
            SimBridge("--instance", str(i))
