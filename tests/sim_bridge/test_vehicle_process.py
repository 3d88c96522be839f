"""The vehicle-process helpers of ``tests/helpers/vehicle.py``: instances are exclusive, the process starts and stops."""

from __future__ import annotations

from tests.helpers.vehicle import SimBridge, _udp_free, reserve_instance


def test_reserved_instance_ports_are_free_and_exclusive() -> None:
    with reserve_instance() as a:
        assert all(_udp_free(p) for p in (14540 + a, 14580 + a, 18570 + a))
        with reserve_instance() as b:
            assert b != a


def test_sim_bridge_process_starts_and_stops_cleanly() -> None:
    with reserve_instance() as i:
        with SimBridge("--instance", str(i)) as sb:
            assert f"instance {i} (sysid {i + 1})" in sb.banner
            assert f"127.0.0.1:{14580 + i}" in sb.banner
        assert sb.returncode == 0
        assert "Traceback" not in sb.stderr
