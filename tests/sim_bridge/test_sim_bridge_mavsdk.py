"""sim-bridge against the real MAVSDK 4.1 (ctypes binding over the bundled C++ library), over UDP.

Also pins down what MAVSDK itself puts on the wire for ``Offboard.set_actuator_control``
and ``set_attitude``, with a fake autopilot made of one pymavlink socket.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
from mavsdk.plugins.action import Action, ActionResult
from mavsdk.plugins.offboard import ActuatorControl, ActuatorControlGroup, Attitude, Offboard, OffboardResult
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry
from pymavlink.dialects.v20 import common as mavlink2

from geopid.lab.link_faults import wait_until
from tests.helpers.vehicle import SimBridge, reserve_instance

pytestmark = pytest.mark.timeout(180)

HOVER_THRUST = 0.425754  # MPC_THR_HOVER of quad_x (normalized collective)
HOVER_U = 0.50075383  # rotor command that hovers quad_x (THR_MDL_FAC 0.3)


until = wait_until


def groups(u: float) -> ActuatorControl:
    # MAVSDK's C++ side reads two groups unconditionally (offboard_impl.cpp send_actuator_control):
    # always pass both; an all-NaN group is not sent.
    return ActuatorControl([ActuatorControlGroup([u] * 4 + [0.0] * 4), ActuatorControlGroup([math.nan] * 8)])


@pytest.fixture()
def sdk() -> Iterator[Mavsdk]:
    with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
        yield m


def test_mavsdk_flies_the_vehicle(sdk: Mavsdk) -> None:
    with reserve_instance() as i, SimBridge("--instance", str(i)) as sb:
        assert sdk.add_any_connection(f"udpin://0.0.0.0:{14540 + i}") == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None and system.get_system_id() == i + 1
        assert system.autopilot_type() == Autopilot.PX4
        assert system.vehicle_type() == Vehicle.MULTICOPTER
        tel, action, offboard, param = Telemetry(system), Action(system), Offboard(system), Param(system)

        assert until(tel.health_all_ok, 10.0), vars(tel.health())
        health = tel.health()
        assert health.is_home_position_ok and health.is_global_position_ok and health.is_armable
        home = tel.home()
        assert home.latitude_deg == pytest.approx(47.397742) and home.absolute_altitude_m == pytest.approx(488.0)
        assert param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
        assert param.get_param_int("COM_OBL_RC_ACT") == 0  # INT32, bytewise
        param.set_param_float("MPC_LAND_SPEED", 1.5)  # land faster: shorter test
        assert param.get_param_float("MPC_LAND_SPEED") == pytest.approx(1.5)

        # Arm and take off (MIS_TAKEOFF_ALT = 2.5 m), then Hold.
        assert action.arm() == ActionResult.SUCCESS
        assert until(tel.armed, 3.0)
        assert action.takeoff() == ActionResult.SUCCESS
        assert until(lambda: tel.in_air() and tel.position().relative_altitude_m > 2.3, 10.0)
        assert until(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0)
        assert tel.position().relative_altitude_m == pytest.approx(2.5, abs=0.3)

        # Attitude set-point, then Offboard: the telemetry attitude follows it.
        target = Attitude(8.0, -6.0, 0.0, HOVER_THRUST / (math.cos(math.radians(8)) * math.cos(math.radians(6))))
        offboard.set_attitude(target)
        assert offboard.start() == OffboardResult.SUCCESS
        assert until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0)
        time.sleep(1.5)
        att = tel.attitude_euler()
        assert att.roll_deg == pytest.approx(8.0, abs=1.0) and att.pitch_deg == pytest.approx(-6.0, abs=1.0)

        # Direct motor commands (our SET_ACTUATOR_CONTROL_TARGET extension): the rotors run them.
        offboard.set_actuator_control(groups(HOVER_U * 1.04))
        assert until(lambda: tel.actuator_output_status().actuator[0] == pytest.approx(HOVER_U * 1.04, abs=1e-6), 2.0)
        out = tel.actuator_output_status()
        assert out.active == 4 and out.actuator[:4] == pytest.approx([HOVER_U * 1.04] * 4, abs=1e-6)
        assert until(lambda: tel.velocity_ned().down_m_s < -0.3, 3.0)  # above hover: climbs
        assert tel.flight_mode() == FlightMode.OFFBOARD

        # Stop the stream: the vehicle leaves Offboard within COM_OF_LOSS_T plus one heartbeat.
        offboard.destroy()  # stops MAVSDK's 20 Hz resend without a mode change
        t_stop = time.monotonic()
        assert until(lambda: tel.flight_mode() != FlightMode.OFFBOARD, 4.0)
        left_after = time.monotonic() - t_stop
        assert 0.8 <= left_after <= 1.0 + 1.0 + 0.3, left_after
        assert tel.flight_mode() == FlightMode.HOLD  # failsafe: hold, then land after COM_FAIL_ACT_T
        status = tel.status_text()
        assert "offboard" in status.text.lower() or "Failsafe" in status.text

        # Land and disarm (COM_DISARM_LAND after touchdown).
        assert action.land() == ActionResult.SUCCESS
        assert until(lambda: tel.flight_mode() == FlightMode.LAND, 3.0)
        assert until(lambda: not tel.armed(), 25.0)
        assert tel.landed_state() == LandedState.ON_GROUND and not tel.in_air()
        assert tel.position().relative_altitude_m == pytest.approx(0.0, abs=0.1)
    assert sb.returncode == 0 and "Traceback" not in sb.stderr


class FakeAutopilot:
    """A UDP socket that sends PX4 Offboard heartbeats to MAVSDK and records what comes back."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.dest = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.received: list[Any] = []
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._beat, self._listen)]
        for t in self._threads:
            t.start()

    def _beat(self) -> None:
        while not self._stop.is_set():
            hb = self.mav.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4)
            self.sock.sendto(hb.pack(self.mav), self.dest)
            self._stop.wait(0.5)

    def _listen(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(4096)
            except OSError:
                continue
            for m in self.rx.parse_buffer(data) or []:
                self.received.append(m)

    def first(self, mtype: str, timeout: float = 3.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in list(self.received):
                if m.get_type() == mtype:
                    return m
            time.sleep(0.02)
        return None

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.sock.close()


def test_what_mavsdk_sends_for_offboard_setpoints(sdk: Mavsdk) -> None:
    with reserve_instance() as i:
        port = 14540 + i
        assert sdk.add_any_connection(f"udpin://0.0.0.0:{port}") == 0
        fake = FakeAutopilot(port)
        try:
            system = sdk.first_autopilot(10.0)
            assert system is not None
            off = Offboard(system)
            off.set_actuator_control(groups(0.3))
            act = fake.first("SET_ACTUATOR_CONTROL_TARGET")
            assert act is not None
            assert act.group_mlx == 0 and (act.target_system, act.target_component) == (1, 1)
            assert act.controls[:4] == pytest.approx([0.3] * 4) and act.controls[4:] == [0.0] * 4
            # MAVSDK stamps time_usec with *milliseconds* of the host's steady clock
            # (offboard_impl.cpp: elapsed_s() * 1e3; CLOCK_MONOTONIC, i.e. time.monotonic()).
            assert act.time_usec == pytest.approx(time.monotonic() * 1000.0, abs=3000)
            off.set_attitude(Attitude(5.0, 0.0, 0.0, 0.6))
            att = fake.first("SET_ATTITUDE_TARGET")
            assert att is not None
            assert att.type_mask == 0b111  # body rates ignored: attitude + thrust
            assert att.thrust == pytest.approx(0.6)
            assert att.q[1] == pytest.approx(math.sin(math.radians(2.5)), abs=1e-6)
            # time_boot_ms: the same milliseconds.
            assert att.time_boot_ms == pytest.approx(time.monotonic() * 1000.0, abs=3000)
            off.destroy()
        finally:
            fake.close()
