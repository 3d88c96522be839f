"""Offboard attitude streaming from user code (our class, and MAVSDK 4.1), and ``companion demo``."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.offboard import OffboardAttitudeStream, OffboardError

pytestmark = pytest.mark.sitl
ROOT = Path(__file__).resolve().parents[2]


def test_offboard_class_climbs_hovers_lands(sitl_vehicle) -> None:
    vehicle = sitl_vehicle()  # real time, the default airframe (hover thrust 0.426)
    messages: list[str] = []
    with OffboardAttitudeStream(
        vehicle.url, rate_hz=50, hover_thrust=0.426, on_message=lambda text, warn: messages.append(text)
    ) as ob:
        with pytest.raises(OffboardError, match="first set-point"):
            ob.start()
        ob.set_attitude_euler(0.0, 0.0, 0.0, thrust=0.0)
        ob.start()
        assert ob.active and ob.in_offboard and ob.vehicle.armed
        t0 = time.monotonic()
        z_ref = -1.5
        while time.monotonic() - t0 < 6.0:
            s = ob.state
            ob.set_attitude_euler(
                0.0, 0.0, 0.0, ob.hover_thrust + 0.08 * (s.position[2] - z_ref) + 0.08 * s.velocity[2]
            )
            time.sleep(0.02)
        assert ob.state.position[2] == pytest.approx(z_ref, abs=0.25)
        # the stream ran at its rate the whole time (>= 50 Hz less scheduling slack)
        assert ob.sent > 0.8 * 50 * 6.0
        ob.land()
        assert not ob.active
        deadline = time.monotonic() + 30
        while ob.vehicle.armed:
            assert time.monotonic() < deadline, messages
            time.sleep(0.1)
    assert any("Armed by external command" in m for m in messages)


def test_offboard_class_stops_when_the_vehicle_is_lost(sitl_vehicle) -> None:
    vehicle = sitl_vehicle()
    with OffboardAttitudeStream(
        vehicle.url, rate_hz=50, heartbeat_timeout=1.5, on_message=lambda text, warn: None
    ) as ob:
        ob.set_attitude_euler(0.0, 0.0, 0.0, thrust=0.3)
        ob.start(arm=False)
        assert ob.active
        vehicle.kill()
        deadline = time.monotonic() + 5.0
        while ob.active:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert "vehicle lost" in ob.lost_reason
        with pytest.raises(OffboardError, match="vehicle lost"):
            ob.arm()


def test_mavsdk_script_flies_our_vehicle(sitl_vehicle) -> None:
    vehicle = sitl_vehicle()
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "mavsdk_offboard_attitude.py"),
            "--url",
            vehicle.url,
            "--altitude",
            "1.5",
            "--hover-time",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "landed and disarmed" in r.stderr
    hovered = [ln for ln in r.stderr.splitlines() if "hovered at" in ln][0]
    height = float(hovered.split("hovered at ")[1].split(" m")[0])
    assert height == pytest.approx(1.5, abs=0.2)


def test_demo_starts_the_vehicle_and_flies(sitl_instance, tmp_path: Path) -> None:
    report = tmp_path / "demo.json"
    companion = Path(sys.executable).parent / "companion"
    r = subprocess.run(
        [
            str(companion),
            "demo",
            "--lockstep",
            "--duration",
            "3",
            "--rerun",
            "off",
            "--instance",
            str(sitl_instance),
            "--report",
            str(report),
            "--vehicle-log",
            str(tmp_path / "vehicle.log"),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "flight summary: paper-helix in motors mode, lockstep" in r.stdout
    import json

    rep = json.loads(report.read_text())
    assert rep["ok"] and rep["scenario"] == "paper-helix" and rep["mission_flown_s"] == pytest.approx(3.0)
    # the vehicle it started is gone again
    from geopid.sitl.ports import instance_free

    deadline = time.monotonic() + 5
    while not instance_free(sitl_instance):
        assert time.monotonic() < deadline
        time.sleep(0.1)
