"""Unit tests of the companion's pure parts: URLs, safety, outputs, control stack, metrics, sequencer, timing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20.common import MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE

from companion.control.reference import Hover, make_reference
from companion.control_stack import ControlStack
from companion.loop import LoopTimer
from companion.metrics import MetricsCollector, steady_state_metrics
from companion.outputs import (
    MODE_INFO,
    AttitudeSetpoint,
    GeometricRateLaw,
    MotorSetpoint,
    OutputMode,
    ThrustMapping,
    WrenchSetpoint,
)
from companion.safety import SafetyConfig, SafetyMonitor, Verdict
from companion.sequencer import (
    Phase,
    Sequencer,
    SequencerConfig,
    VehicleView,
)
from companion.session import scenario_airframe
from companion.state_estimate import make_state
from companion.urls import UrlError, parse_url
from geopid.scenario import load_scenario
from geopid.so3 import exp, matrix_from_euler_zyx, quat_from_matrix
from mixer.airframe import default_airframe

# -- URLs ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "url, expected",
    [
        ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540"),
        ("udp://:14541", "udpin:0.0.0.0:14541"),
        ("udpout://127.0.0.1:14580", "udpout:127.0.0.1:14580"),
        ("tcp://localhost:5760", "tcp:localhost:5760"),
        ("tcpout://10.0.0.2:5760", "tcp:10.0.0.2:5760"),
        ("tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760"),
        ("serial:///dev/ttyACM0:921600", "/dev/ttyACM0"),
        ("udpin:127.0.0.1:14540", "udpin:127.0.0.1:14540"),
    ],
)
def test_url_translation(url: str, expected: str) -> None:
    assert parse_url(url).pymavlink == expected


def test_url_serial_baud() -> None:
    assert parse_url("serial:///dev/ttyACM0:921600").baud == 921600
    assert parse_url("serial:///dev/ttyUSB0").baud == 57600


@pytest.mark.parametrize(
    "url",
    [
        "",
        "udpin://0.0.0.0",
        "http://x:1",
        "udpout://:14540",
        "udpin://0.0.0.0:70000",
        "udpin://0.0.0.0:abc",
        "14540",
        "serial://",
    ],
)
def test_url_errors_name_the_forms(url: str) -> None:
    with pytest.raises(UrlError, match="udpin://HOST:PORT"):
        parse_url(url)


# -- safety --------------------------------------------------------------------------------


def test_safety_verdicts() -> None:
    m = SafetyMonitor(SafetyConfig(stale_state_s=0.2, heartbeat_timeout_s=3.0))
    assert m.check(0.1, 1.0) is Verdict.OK
    assert m.check(0.25, 1.0) is Verdict.STATE_STALE
    assert m.check(0.1, 3.5) is Verdict.HEARTBEAT_LOST
    lock = SafetyMonitor(SafetyConfig(), lockstep=True)
    assert lock.check(0.5, 0.0) is Verdict.OK and lock.check(1.5, 0.0) is Verdict.STATE_STALE
    with pytest.raises(ValueError, match="stale_state_s"):
        SafetyConfig(stale_state_s=-1.0)


# -- outputs -------------------------------------------------------------------------------


def test_thrust_mapping_from_airframe_and_override() -> None:
    af = default_airframe()
    tm = ThrustMapping(af)
    # hover: m g / T_max (PX4 MPC_THR_HOVER); T_max = 4 rotors x 25 N
    assert tm.hover == pytest.approx(af.weight / 100.0)
    assert tm.normalize(af.weight)[0] == pytest.approx(tm.hover)
    assert tm.normalize(50.0) == (pytest.approx(0.5), False)
    assert tm.normalize(150.0) == (1.0, True) and tm.normalize(-1.0) == (0.0, True)
    real = ThrustMapping(af, hover_thrust=0.6)
    assert real.normalize(af.weight)[0] == pytest.approx(0.6)
    assert real.newtons(0.3) == pytest.approx(af.weight / 2.0)
    with pytest.raises(ValueError, match="hover thrust"):
        ThrustMapping(af, hover_thrust=1.2)


def test_rate_law_drives_the_error_down_and_limits() -> None:
    law = GeometricRateLaw()
    R_d = np.eye(3)
    R = exp(np.array((0.2, 0.0, 0.0)))  # rolled right by 0.2 rad
    w, lim = law.update(R, R_d, np.zeros(3))
    assert w[0] < 0.0 and abs(w[1]) < 1e-12 and not lim  # roll back
    assert w[0] == pytest.approx(-6.5 * math.sin(0.2))
    # feed-forward: at R = R_d the set-point is Omega_d itself
    w2, _ = law.update(R_d, R_d, np.array((0.0, 0.0, 0.5)))
    np.testing.assert_allclose(w2, (0.0, 0.0, 0.5))
    w3, lim3 = law.update(exp(np.array((0.0, 3.0, 0.0))), R_d, np.array((0.0, 9.0, 0.0)))
    assert lim3 and abs(w3[1]) <= math.radians(220.0) + 1e-12


def _helix_scenario(**over: str):
    return load_scenario("paper-helix", [f"{k}={v}" for k, v in over.items()])


def test_control_stack_modes_at_hover() -> None:
    sc = load_scenario("hover")
    af = scenario_airframe(sc)
    ref = Hover((0.0, 0.0, -2.0), 0.3).sample(0.0)
    st = make_state(
        0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), quat_from_matrix(matrix_from_euler_zyx(0, 0, 0.3)), (0.0, 0.0, 0.0), 0.0
    )
    motors = ControlStack(sc, af, OutputMode.MOTORS, 0.01).step(st, ref)
    assert isinstance(motors.setpoint, MotorSetpoint)
    assert motors.thrust_n == pytest.approx(af.weight, rel=1e-6)
    np.testing.assert_allclose(motors.torque, 0.0, atol=1e-9)
    assert motors.attitude_error == pytest.approx(0.0, abs=1e-7)
    att = ControlStack(sc, af, OutputMode.ATTITUDE, 0.01).step(st, ref)
    assert isinstance(att.setpoint, AttitudeSetpoint) and att.setpoint.type_mask == 0
    assert att.setpoint.thrust == pytest.approx(af.weight / af.max_total_thrust)
    np.testing.assert_allclose(att.setpoint.q, quat_from_matrix(matrix_from_euler_zyx(0, 0, 0.3)), atol=1e-9)
    rates = ControlStack(sc, af, OutputMode.RATES, 0.01).step(st, ref)
    assert rates.setpoint.type_mask == 128 and np.allclose(rates.setpoint.body_rates, 0.0, atol=1e-9)
    assert rates.torque is None


def test_control_stack_wrench_mode_is_the_law_without_the_allocator() -> None:
    sc = load_scenario("paper-helix")
    af = scenario_airframe(sc)
    ref = make_reference(sc.reference).sample(0.0)
    R = exp(np.array((0.1, -0.2, 0.05))) @ matrix_from_euler_zyx(0, 0, ref.yaw)
    st = make_state(0.0, ref.position + 0.3, ref.velocity, quat_from_matrix(R), (0.2, -0.1, 0.3), 0.0)
    wrench = ControlStack(sc, af, OutputMode.WRENCH, 0.01)
    motors = ControlStack(sc, af, OutputMode.MOTORS, 0.01)
    assert wrench.allocator is None and wrench.thrust_map is None and wrench._fast
    w, m = wrench.step(st, ref), motors.step(st, ref)
    assert isinstance(w.setpoint, WrenchSetpoint)
    assert w.setpoint.thrust == w.thrust_n == w.thrust_demand == m.thrust_demand
    np.testing.assert_array_equal(w.setpoint.torque, w.torque_demand)
    np.testing.assert_array_equal(w.torque, w.torque_demand)
    np.testing.assert_array_equal(w.torque_demand, m.torque_demand)  # the same law, before the allocator
    assert not w.actuator_saturated and w.saturated == w.position_saturated
    assert isinstance(wrench.idle(None), WrenchSetpoint)


def test_output_modes_on_the_link() -> None:
    assert OutputMode.link_modes() == (OutputMode.MOTORS, OutputMode.ATTITUDE, OutputMode.RATES)
    assert OutputMode.parse("Motors") is OutputMode.MOTORS
    with pytest.raises(ValueError, match="in-process only"):
        OutputMode.parse("wrench")
    with pytest.raises(ValueError, match="allowed: motors, attitude, rates"):
        OutputMode.parse("torque")
    assert set(OutputMode) == set(MODE_INFO)


def test_control_stack_law_from_the_registry() -> None:
    from companion.control.attitude import EulerPID, GeometricPID
    from geopid.scenario import ScenarioError

    af = default_airframe()
    sc = load_scenario("hover", ["control.attitude=geometric_pdd"])
    with pytest.raises(ScenarioError, match=r"control\.attitude: 'geometric_pdd' .*did you mean 'geometric_pd'"):
        ControlStack(sc, af, OutputMode.MOTORS, 0.01)
    ControlStack(sc, af, OutputMode.ATTITUDE, 0.01)  # no law on the companion in the attitude modes
    eu = ControlStack(load_scenario("hover", ["control.attitude=euler_pid"]), af, OutputMode.MOTORS, 0.01)
    assert isinstance(eu.attitude, EulerPID) and not eu._fast
    hover = load_scenario("hover")
    law = GeometricPID(af, (1.0, 1.1, 1.2), 2.0, 1.5, 0.8)
    assert ControlStack(hover, af, OutputMode.MOTORS, 0.01, attitude=law)._fast  # a registered class: fast path
    with pytest.raises(ValueError, match="update"):
        ControlStack(hover, af, OutputMode.MOTORS, 0.01, attitude=object())
    with pytest.raises(ValueError, match="no attitude law"):
        ControlStack(hover, af, OutputMode.RATES, 0.01, attitude=law)


def test_control_stack_motors_respects_rotor_limits() -> None:
    sc = load_scenario("hover")
    af = scenario_airframe(sc)
    stack = ControlStack(sc, af, OutputMode.MOTORS, 0.01)
    ref = Hover((0.0, 0.0, -2.0), 0.0).sample(0.0)
    # far below the reference and upside down: a huge demand
    st = make_state(0.0, (0.0, 0.0, 20.0), (0.0, 0.0, 5.0), (0.0, 1.0, 0.0, 0.0), (3.0, -2.0, 1.0), 0.0)
    out = stack.step(st, ref)
    u = out.setpoint.commands
    assert np.all((u >= 0.0) & (u <= 1.0)) and out.saturated
    assert out.thrust_n <= af.max_total_thrust + 1e-9


def test_control_stack_rejects_nonfinite() -> None:
    sc = load_scenario("hover")
    stack = ControlStack(sc, scenario_airframe(sc), OutputMode.MOTORS, 0.01)
    ref = Hover((0.0, 0.0, -2.0), 0.0).sample(0.0)
    st = make_state(0.0, (math.nan, 0.0, -2.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError):
        stack.step(st, ref)


# -- metrics -----------------------------------------------------------------------------------


def test_metrics_window_and_divergence() -> None:
    t = np.arange(0.0, 30.0, 0.01)
    att = np.where(t >= 20.0, math.radians(2.0), math.radians(10.0))
    m = steady_state_metrics(t, att, np.full(t.size, 0.1), np.full(t.size, 0.05), np.full(t.size, 0.2), 10.0)
    assert m.att_rms_deg == pytest.approx(2.0) and m.att_max_deg == pytest.approx(2.0)
    assert m.n == 1000 and m.omega_rms == pytest.approx(0.1) and m.pos_rms_m == pytest.approx(0.05)
    assert m.tau_mean == pytest.approx(0.2) and not m.diverged
    bad = att.copy()
    bad[-1] = math.radians(120.0)
    assert steady_state_metrics(t, bad, t * 0, t * 0, None, 10.0).diverged
    assert steady_state_metrics(t, att, t * math.nan, t * 0, None, 10.0).diverged
    c = MetricsCollector(with_torque=False, capacity=4)
    for k in range(10):
        c.add(k * 0.5, 0.01, 0.0, 0.0)
    assert c.n == 10 and c.metrics(2.0).tau_mean is None and c.metrics(2.0).n == 4


# -- sequencer ------------------------------------------------------------------------------------


def _state(t: float, p=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), yaw: float = 0.0):
    return make_state(t, p, v, quat_from_matrix(matrix_from_euler_zyx(0, 0, yaw)), (0.0, 0.0, 0.0), t)


def test_sequencer_handshake_order_and_mission_clock() -> None:
    sc = _helix_scenario()
    seq = Sequencer(
        make_reference(sc.reference), SequencerConfig(duration=2.0, prestream_s=0.5), start_offset=sc.initial.offset
    )
    dt = 0.01
    sent: list[tuple[float, int, tuple]] = []
    ground = VehicleView(armed=False, offboard=False, landed=True, ready=True, status="STANDBY")
    view = ground
    t = 0.0
    mission_times = []
    while not seq.finished and t < 60.0:
        p = seq.start_position if seq.phase in (Phase.SETTLE, Phase.MISSION) else (0.0, 0.0, 0.0)
        if seq.phase == Phase.LAND:
            p = (0.0, 0.0, 0.0)
        plan = seq.tick(t, _state(t, p, yaw=seq.start_yaw if seq.phase != Phase.WAIT_STATE else 0.0), view)
        for c in plan.commands:
            sent.append((t, c.command, c.params))
            seq.on_ack(c.command, 0)  # the vehicle accepts everything
            if c.command == MAV_CMD_DO_SET_MODE:
                view = VehicleView(armed=view.armed, offboard=True, landed=view.landed, ready=True)
            elif c.command == MAV_CMD_COMPONENT_ARM_DISARM:
                view = VehicleView(armed=c.params[0] > 0.5, offboard=True, landed=view.landed, ready=True)
        if plan.mission_time is not None:
            mission_times.append(plan.mission_time)
        t = round(t + dt, 10)
    assert seq.phase == Phase.DONE, seq.error
    cmds = [(c, p[0]) for _, c, p in sent]
    assert cmds == [(176, 1.0), (400, 1.0), (400, 0.0)]  # stream first, then OFFBOARD, then arm; disarm last
    assert sent[0][0] >= 0.5  # pre-stream before the switch
    assert sent[0][2][1] == 6.0  # PX4 main mode OFFBOARD
    phases = [p for _, p in seq.history]
    assert phases == [
        Phase.WAIT_STATE,
        Phase.PRESTREAM,
        Phase.OFFBOARD,
        Phase.ARM,
        Phase.TAKEOFF,
        Phase.SETTLE,
        Phase.MISSION,
        Phase.LAND,
        Phase.DISARM,
        Phase.DONE,
    ]
    assert mission_times[0] == 0.0 and mission_times[-1] == pytest.approx(2.0 - dt)
    np.testing.assert_allclose(np.diff(mission_times), dt, atol=1e-9)
    # the initial condition is b_d(0) + offset, heading psi_d(0)
    r0 = make_reference(sc.reference).sample(0.0)
    np.testing.assert_allclose(seq.start_position, r0.position + np.asarray(sc.initial.offset))
    assert seq.start_yaw == pytest.approx(r0.yaw)


def test_sequencer_refusal_retried_then_fails() -> None:
    sc = load_scenario("hover")
    seq = Sequencer(
        make_reference(sc.reference), SequencerConfig(prestream_s=0.1, command_retries=2, retry_delay_s=0.1)
    )
    view = VehicleView(armed=False, offboard=False, landed=True, ready=True)
    t, sent = 0.0, 0
    while not seq.finished and t < 20.0:
        plan = seq.tick(t, _state(t), view)
        for c in plan.commands:
            sent += 1
            seq.on_ack(c.command, 1, "MAV_RESULT_TEMPORARILY_REJECTED")
        t += 0.01
    assert seq.phase == Phase.FAILED and sent == 3
    assert "OFFBOARD" in seq.error and "TEMPORARILY_REJECTED" in seq.error


def test_sequencer_no_answer_times_out() -> None:
    sc = load_scenario("hover")
    seq = Sequencer(
        make_reference(sc.reference), SequencerConfig(prestream_s=0.1, command_retries=1, command_timeout_s=0.2)
    )
    view = VehicleView(armed=False, offboard=False, landed=True, ready=True)
    t = 0.0
    while not seq.finished and t < 5.0:
        seq.tick(t, _state(t), view)
        t += 0.01
    assert seq.phase == Phase.FAILED and "did not answer" in seq.error


def test_sequencer_waits_for_a_ready_vehicle() -> None:
    sc = load_scenario("hover")
    seq = Sequencer(make_reference(sc.reference), SequencerConfig(wait_state_timeout_s=1.0))
    t = 0.0
    while not seq.finished and t < 5.0:
        seq.tick(t, _state(t), VehicleView(ready=False, status="CALIBRATING"))
        t += 0.01
    assert seq.phase == Phase.FAILED and "CALIBRATING" in seq.error


def test_sequencer_land_request_in_flight() -> None:
    sc = load_scenario("hover")
    seq = Sequencer(make_reference(sc.reference), SequencerConfig(prestream_s=0.0))
    armed = VehicleView(armed=True, offboard=True, landed=False, ready=True)
    seq.tick(0.0, _state(0.0), armed)
    plan = seq.tick(0.01, _state(0.01, (0.5, 0.0, -1.0)), armed)  # already offboard and armed: arms again
    assert [c.command for c in plan.commands] == [400] and seq.phase == Phase.ARM
    seq.tick(0.015, _state(0.015, (0.5, 0.0, -1.0)), armed)
    assert seq.phase == Phase.ARM  # a heartbeat that said "armed" all along is no answer
    seq.on_ack(400, 0, "MAV_RESULT_ACCEPTED")
    seq.tick(0.018, _state(0.018, (0.5, 0.0, -1.0)), armed)
    assert seq.phase == Phase.TAKEOFF
    seq.request_land("test")
    assert seq.phase == Phase.LAND
    plan = seq.tick(0.02, _state(0.02, (0.5, 0.0, -1.0)), armed)
    # the descent starts where the vehicle is and ends below the ground (z = 0 + overshoot)
    assert plan.reference is not None
    np.testing.assert_allclose(plan.reference.position, (0.5, 0.0, -1.0), atol=1e-3)
    end = seq._segment.sample(1e9).position  # type: ignore[union-attr]
    assert end[2] == pytest.approx(SequencerConfig().land_overshoot_m)


@pytest.mark.parametrize("altitude", [2.0, 120.0])
def test_sequencer_land_timeout_counts_from_the_planned_descent(altitude: float) -> None:
    """From 120 m the descent at land_speed 0.5 m/s takes 241 s: a vehicle that follows it lands
    (a fixed 40 s limit failed it); one that stays up fails land_timeout_s after the plan's end."""
    cfg = SequencerConfig(prestream_s=0.0, land_timeout_s=10.0)
    armed = VehicleView(armed=True, offboard=True, landed=False, ready=True)
    results = {}
    for follows in (True, False):
        seq = Sequencer(make_reference(load_scenario("hover").reference), cfg)
        seq.tick(0.0, _state(0.0), armed)
        seq.tick(0.01, _state(0.01, (0.0, 0.0, -altitude)), armed)  # sends the arm command
        seq.on_ack(400, 0, "MAV_RESULT_ACCEPTED")
        seq.tick(0.015, _state(0.015, (0.0, 0.0, -altitude)), armed)
        assert seq.phase == Phase.TAKEOFF
        seq.request_land("test")
        t0 = seq.phase_since  # the descent is planned from the request
        planned = seq._segment.end - t0  # type: ignore[union-attr]
        assert planned == pytest.approx((altitude + cfg.land_overshoot_m) / cfg.land_speed)
        t = t0
        while not seq.finished and seq.phase == Phase.LAND and t < t0 + planned + 30.0:
            t = round(t + 0.1, 10)
            z = min(0.0, float(seq._segment.sample(t).position[2])) if follows else -altitude  # type: ignore[union-attr]
            on_ground = follows and z == 0.0
            view = VehicleView(armed=True, offboard=True, landed=on_ground, ready=True)
            seq.tick(t, _state(t, (0.0, 0.0, z)), view)
        results[follows] = (seq.phase, seq.error, t - t0)
    assert results[True][0] == Phase.DISARM, results[True]
    phase, error, at = results[False]
    assert phase == Phase.FAILED and "not landed 10 s after the planned" in error, results[False]
    assert planned + 10.0 <= at <= planned + 10.0 + 0.2


# -- loop timing ---------------------------------------------------------------------------------------


def test_loop_timer_stats() -> None:
    lt = LoopTimer("realtime", 0.004)
    for k in range(1000):
        lt.add(k * 0.004 + (0.001 if k == 500 else 0.0), 0.001 if k == 500 else 0.00001, 0.0002)
    lt.missed = 2
    s = lt.stats()
    assert s.ticks == 1000 and s.loop_hz == pytest.approx(250.0, rel=1e-3)
    assert s.jitter_max_ms == pytest.approx(1.0) and s.jitter_p50_ms == pytest.approx(0.01)
    assert s.missed_deadlines == 2 and s.step_p99_ms == pytest.approx(0.2)
    ls = LoopTimer("lockstep", 0.01)
    for k in range(100):
        ls.add(k * 0.01, 0.0, 1e-4)
    assert ls.stats().jitter_max_ms == pytest.approx(0.0, abs=1e-9) and ls.stats().loop_hz == pytest.approx(100.0)


# -- flight: safety rules and the re-send of the last set-point ---------------------------------------------


def _flight(mode: OutputMode = OutputMode.MOTORS):
    from companion.flight import Flight

    sc = load_scenario("hover")
    return Flight(
        sc,
        scenario_airframe(sc),
        mode,
        0.01,
        SequencerConfig(duration=1.0, prestream_s=0.0),
        SafetyMonitor(SafetyConfig()),
    )


def _fly_to_mission(f, t0: float = 0.0):
    view = VehicleView(armed=True, offboard=True, landed=False, ready=True)
    sc = f.scenario
    r0 = make_reference(sc.reference).sample(0.0)
    p0 = r0.position + np.asarray(sc.initial.offset)
    t = t0
    # The vehicle is seen disarmed first, then its heartbeat answers the ARM.
    f.tick(t, _state(t, p0, yaw=r0.yaw), VehicleView(armed=False, offboard=True, landed=True, ready=True))
    t = round(t + 0.01, 6)
    while f.sequencer.phase != Phase.MISSION and t < t0 + 30.0:
        f.tick(t, _state(t, p0, yaw=r0.yaw), view)
        t = round(t + 0.01, 6)
    assert f.sequencer.phase == Phase.MISSION
    return t, view, p0, r0.yaw


def test_flight_resends_the_last_setpoint_without_a_new_state() -> None:
    f = _flight()
    t, view, p0, yaw = _fly_to_mission(f)
    st = _state(t, p0, yaw=yaw)
    a = f.tick(t, st, view)
    steps = f.steps
    b = f.tick(t, st, view)  # the same state again (the loop runs faster than the state stream)
    assert b.setpoint is a.setpoint and b.control is None and f.steps == steps
    c = f.tick(t + 0.01, _state(t + 0.01, p0, yaw=yaw), view)
    assert c.control is not None and f.steps == steps + 1


def test_flight_never_sends_a_nonfinite_setpoint() -> None:
    f = _flight()
    t, view, p0, yaw = _fly_to_mission(f)
    bad = make_state(t, (0.0, 0.0, -2.0), (math.inf, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), t)
    out = f.tick(t, bad, view)
    assert out.setpoint is None and f.finished and "not finite" in f.result.error
    assert f.tick(t + 0.01, _state(t + 0.01, p0), view).setpoint is None  # and stays silent


def test_flight_stale_state_and_lost_heartbeat_stop_the_stream() -> None:
    f = _flight()
    t, view, p0, yaw = _fly_to_mission(f)
    assert f.check_safety(0.1, 0.5) is Verdict.OK and not f.finished
    assert f.check_safety(0.25, 0.5) is Verdict.STATE_STALE
    assert f.finished and "no vehicle state for 0.2 s" in f.result.error and not f.result.vehicle_lost
    assert f.tick(t, _state(t, p0), view).setpoint is None
    g = _flight()
    _fly_to_mission(g)
    g.check_safety(0.0, 3.5)
    assert g.finished and g.result.vehicle_lost and "no heartbeat for 3 s" in g.result.error


def test_flight_metrics_only_on_mission_ticks() -> None:
    f = _flight(OutputMode.ATTITUDE)
    t, view, p0, yaw = _fly_to_mission(f)
    for _k in range(50):
        f.tick(t, _state(t, p0, yaw=yaw), view)
        t = round(t + 0.01, 6)
    d = f.metrics.data
    # the tick that entered MISSION was t_m = 0, then 50 more
    assert d.shape[0] == 51 and d[0, 0] == 0.0 and np.all(np.isnan(d[:, 4]))  # no torque in attitude mode
    m = f.mission_metrics()
    assert m.tau_mean is None and m.n == 51
