"""Tests of the PX4-style control laws (geopid.px4): signs, limits, anti-windup, closed loop."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geopid.px4 import (
    AttitudeControl,
    AttitudeGains,
    PositionControl,
    PositionControlParams,
    Px4Cascade,
    RateControl,
    RateGains,
    body_z_to_attitude,
    hover_thrust,
    newton_metres_to_torque,
    newtons_to_thrust,
    thrust_to_attitude,
    thrust_to_newtons,
    torque_scale,
    torque_to_newton_metres,
)
from geopid.px4.attitude_control import quat_from_two_vectors
from geopid.so3 import (
    angle,
    euler_zyx_from_matrix,
    exp,
    matrix_from_euler_zyx,
    matrix_from_quat,
    quat_from_matrix,
)
from mixer.airframe import default_airframe
from mixer.effectiveness import effectiveness_matrix

DEG = math.pi / 180.0
J_PAPER = np.diag((0.0820, 0.0845, 0.1377))
LEVEL = np.array((1.0, 0.0, 0.0, 0.0))
NAN = math.nan


@pytest.fixture(scope="module")
def airframe():
    return default_airframe()


def q_euler(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    return quat_from_matrix(matrix_from_euler_zyx(roll_deg * DEG, pitch_deg * DEG, yaw_deg * DEG))


# --------------------------------------------------------------------------- thrust mapping


def test_thrust_mapping_round_trip_and_hover(airframe):
    t_max = airframe.max_total_thrust
    assert t_max == pytest.approx(100.0)  # 4 rotors x 25 N in the bundled quad-X
    assert thrust_to_newtons(1.0, airframe) == pytest.approx(t_max)
    assert thrust_to_newtons(0.0, airframe) == 0.0
    for x in (0.0, 0.1, 0.4257, 0.9, 1.0):
        assert newtons_to_thrust(thrust_to_newtons(x, airframe), airframe) == pytest.approx(x, abs=1e-15)
    h = hover_thrust(airframe)
    assert thrust_to_newtons(h, airframe) == pytest.approx(airframe.mass * airframe.gravity)
    assert h == pytest.approx(4.34 * 9.81 / 100.0)
    with pytest.raises(ValueError):
        thrust_to_newtons(math.nan, airframe)
    with pytest.raises(ValueError):
        newtons_to_thrust(math.inf, airframe)


def test_torque_scale_max_is_the_best_corner_of_the_rotor_box(airframe):
    # "max": the largest torque each axis can produce alone with rotor thrusts in [0, 1].
    b = effectiveness_matrix(airframe)
    corners = np.array([[(k >> i) & 1 for i in range(airframe.n_rotors)] for k in range(2**airframe.n_rotors)], float)
    best = (b[0:3] @ corners.T).max(axis=1)
    np.testing.assert_allclose(torque_scale(airframe, "max"), best, rtol=1e-12)


def test_torque_scale_px4_matches_hand_derivation_for_quad_x(airframe):
    # For a symmetric quad-X with arm offsets (l, l), PX4's normalisation gives
    # roll/pitch 2 sqrt(2) ct l and yaw 4 ct |km| N m per unit normalized torque.
    ct, l, km = 25.0, 0.212132, 0.05
    np.testing.assert_allclose(
        torque_scale(airframe, "px4"), (2 * math.sqrt(2) * ct * l, 2 * math.sqrt(2) * ct * l, 4 * ct * km), rtol=1e-6
    )
    # ... i.e. a unit roll command asks the rotors for thrust changes of 1/sqrt(2), PX4's
    # "a full roll command saturates the actuators" scaling.
    b = effectiveness_matrix(airframe)
    dt = np.linalg.pinv(b) @ np.concatenate((torque_scale(airframe, "px4") * (1.0, 0.0, 0.0), np.zeros(3)))
    np.testing.assert_allclose(np.abs(dt), 1.0 / math.sqrt(2.0), rtol=1e-6)
    bogus: Any = "bogus"  # not one of the Literal names: the run-time check must refuse it
    with pytest.raises(ValueError):
        torque_scale(airframe, bogus)


def test_torque_mapping_round_trip(airframe):
    scale = torque_scale(airframe)
    u = np.array((0.3, -0.7, 0.05))
    tau = torque_to_newton_metres(u, scale)
    np.testing.assert_allclose(tau, u * scale)
    np.testing.assert_allclose(newton_metres_to_torque(tau, scale), u, rtol=1e-15)
    with pytest.raises(ValueError):
        torque_to_newton_metres((0.0, math.nan, 0.0), scale)


# --------------------------------------------------------------------------- attitude P


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_attitude_rate_points_toward_setpoint_on_each_axis(axis, sign):
    ctl = AttitudeControl()
    angles = [0.0, 0.0, 0.0]
    angles[axis] = sign * 10.0
    rate = ctl.update(LEVEL, q_euler(*angles))
    # Right sign on the right axis, nothing on the others (from level, Euler = body axes).
    assert math.copysign(1.0, rate[axis]) == sign
    others = [i for i in range(3) if i != axis]
    np.testing.assert_allclose(rate[others], 0.0, atol=1e-12)
    # Magnitude: P * 2 sin(angle/2), with the small-error yaw gain equal to MC_YAW_P.
    p = (4.0, 4.0, 2.8)[axis]
    assert abs(rate[axis]) == pytest.approx(p * 2.0 * math.sin(5.0 * DEG), rel=2e-3)


def test_attitude_small_error_in_body_frame_from_any_attitude():
    rng = np.random.default_rng(7)
    ctl = AttitudeControl()
    for _ in range(20):
        r = exp(rng.normal(size=3))
        delta = rng.normal(size=3) * 0.003  # small body-frame error rotation (rad)
        rate = ctl.update(quat_from_matrix(r), quat_from_matrix(r @ exp(delta)))
        # Linearised law: rate = diag(MC_ROLL_P, MC_PITCH_P, MC_YAW_P) delta; the
        # tilt/yaw split only adds terms of second order in |delta|.
        np.testing.assert_allclose(rate, np.array((4.0, 4.0, 2.8)) * delta, atol=3.0 * float(delta @ delta) + 1e-9)


def test_attitude_antipodal_setpoint_is_the_same_rotation():
    ctl = AttitudeControl()
    q = q_euler(5, -10, 30)
    qd = q_euler(-20, 15, 120)
    np.testing.assert_allclose(ctl.update(q, qd), ctl.update(-q, -qd), atol=1e-12)


def test_yaw_weight_reduces_yaw_priority():
    # Combined error: 20 deg of tilt and 90 deg of heading. The pure tilt correction
    # from the current heading is a rotation about body y only.
    qd = q_euler(20, 0, 90)
    off_tilt = {}
    yaw_rate = {}
    for w in (0.0, 0.4, 1.0):
        r = AttitudeControl(AttitudeGains(yaw_weight=w)).update(LEVEL, qd)
        off_tilt[w] = math.degrees(math.atan2(abs(r[0]), abs(r[1])))  # angle of the xy rate from pure tilt
        yaw_rate[w] = r[2]
    # Weight 0: tilt only, no yaw at all; the tilt command is the full pure-tilt one.
    assert off_tilt[0.0] == pytest.approx(0.0, abs=1e-9)
    assert yaw_rate[0.0] == pytest.approx(0.0, abs=1e-12)
    # The more yaw weight, the more the roll/pitch command is bent away from pure tilt.
    assert off_tilt[0.4] < 0.5 * off_tilt[1.0]
    assert off_tilt[1.0] == pytest.approx(45.0, abs=1.0)
    # The yaw gain is compensated: a small pure yaw error gets the same rate whatever the weight.
    small_yaw = [
        AttitudeControl(AttitudeGains(yaw_weight=w)).update(LEVEL, q_euler(0, 0, 3))[2] for w in (0.2, 0.4, 1.0)
    ]
    np.testing.assert_allclose(small_yaw, small_yaw[0], rtol=2e-3)


def test_attitude_rate_limits_hold():
    ctl = AttitudeControl()
    lim = np.radians((220.0, 220.0, 200.0))
    np.testing.assert_allclose(ctl.rate_limit, lim)
    rate = ctl.update(LEVEL, q_euler(170, -80, 170))
    assert np.all(np.abs(rate) <= lim + 1e-12)
    assert np.any(np.isclose(np.abs(rate), lim))  # the demand is large enough to hit a limit
    ctl.set_rate_limit((0.5, 0.4, 0.3))
    rate = ctl.update(LEVEL, q_euler(60, 60, 60), yawspeed_setpoint=10.0)
    np.testing.assert_allclose(np.abs(rate), (0.5, 0.4, 0.3))
    with pytest.raises(ValueError):
        ctl.set_rate_limit((0.5, 0.0, 0.3))


def test_yawspeed_feedforward_is_about_world_z():
    ctl = AttitudeControl()
    np.testing.assert_allclose(ctl.update(LEVEL, LEVEL, yawspeed_setpoint=0.5), (0.0, 0.0, 0.5), atol=1e-12)
    # Rolled 90 deg right: world down is body +y, so a world yaw rate is a body pitch rate.
    q = q_euler(90, 0, 0)
    np.testing.assert_allclose(ctl.update(q, q, yawspeed_setpoint=0.5), (0.0, 0.5, 0.0), atol=1e-12)


def test_attitude_rejects_nan():
    ctl = AttitudeControl()
    with pytest.raises(ValueError):
        ctl.update((math.nan, 0, 0, 0), LEVEL)
    with pytest.raises(ValueError):
        ctl.update(LEVEL, (1.0, 0.0, math.nan, 0.0))
    with pytest.raises(ValueError):
        ctl.update(LEVEL, LEVEL, yawspeed_setpoint=math.nan)
    with pytest.raises(ValueError):
        ctl.update(LEVEL, (0.0, 0.0, 0.0, 0.0))


@settings(max_examples=200, deadline=None)
@given(
    rv=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    ax=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1),
    err_deg=st.floats(1.0, 175.0),
    yaw_weight=st.floats(0.05, 1.0),
)
def test_attitude_command_always_reduces_the_error(rv, ax, err_deg, yaw_weight):
    # Kinematically, flying the commanded rate for an instant shrinks the attitude
    # error angle, from any attitude, for any error below 175 deg and any non-zero yaw
    # weight (weight 0 deliberately ignores a pure heading error).
    r = exp(np.array(rv))
    a = np.array(ax) / np.linalg.norm(ax)
    r_d = r @ exp(a * err_deg * DEG)
    rate = AttitudeControl(AttitudeGains(yaw_weight=yaw_weight)).update(quat_from_matrix(r), quat_from_matrix(r_d))
    assert np.all(np.abs(rate) <= np.radians((220.0, 220.0, 200.0)) + 1e-12)
    h = 1e-5
    assert angle(r_d.T @ r @ exp(h * rate)) < angle(r_d.T @ r)


def test_quat_from_two_vectors_including_opposite():
    rng = np.random.default_rng(3)
    for _ in range(10):
        a, b = rng.normal(size=3), rng.normal(size=3)
        q = quat_from_two_vectors(a, b)
        np.testing.assert_allclose(matrix_from_quat(q) @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
    z = np.array((0.0, 0.0, 1.0))
    q = quat_from_two_vectors(z, -z)
    np.testing.assert_allclose(matrix_from_quat(q) @ z, -z, atol=1e-12)


# --------------------------------------------------------------------------- rate PID


def test_rate_pid_signs_and_first_step():
    rc = RateControl()
    e = np.array((0.2, -0.1, 0.3))
    u = rc.update(np.zeros(3), e, np.zeros(3), 0.004)
    # First step: integral still zero, so u = P e exactly (FF default 0).
    np.testing.assert_allclose(u, np.array((0.15, 0.15, 0.2)) * e, rtol=1e-15)
    # Derivative on the measurement: positive angular acceleration pushes negative.
    rc2 = RateControl()
    u_d = rc2.update(np.zeros(3), np.zeros(3), np.array((10.0, 10.0, 10.0)), 0.004)
    np.testing.assert_allclose(u_d, (-0.03, -0.03, 0.0), atol=1e-15)


def test_rate_gain_k_scales_pid_not_ff():
    rc = RateControl(RateGains(k=(2.0, 2.0, 2.0), ff=(0.1, 0.1, 0.1)))
    p, i, d, ff = rc.gains
    np.testing.assert_allclose(p, (0.3, 0.3, 0.4))
    np.testing.assert_allclose(i, (0.4, 0.4, 0.2))
    np.testing.assert_allclose(d, (0.006, 0.006, 0.0))
    np.testing.assert_allclose(ff, (0.1, 0.1, 0.1))


def test_rate_integrator_accumulates_and_is_limited():
    rc = RateControl()
    e = np.array((0.5, -0.5, 0.5))  # rad/s, small enough that i_factor ~ 1
    dt = 0.004
    for _ in range(100):
        rc.update(np.zeros(3), e, np.zeros(3), dt)
    i_factor = 1.0 - (0.5 / math.radians(400.0)) ** 2
    np.testing.assert_allclose(rc.integral, np.array((0.2, 0.2, 0.1)) * e * dt * 100 * i_factor, rtol=1e-12)
    for _ in range(5000):
        rc.update(np.zeros(3), e, np.zeros(3), dt)
    np.testing.assert_allclose(rc.integral, (0.3, -0.3, 0.3))  # MC_*R_INT_LIM
    rc.set_integrator_limit((0.1, 0.1, 0.1))
    np.testing.assert_allclose(rc.integral, (0.1, -0.1, 0.1))


def test_rate_integrator_freezes_in_the_saturated_direction_only():
    rc = RateControl()
    dt = 0.004
    rc.set_saturation_status(positive=[True, False, False], negative=[False, True, False])
    for _ in range(50):
        rc.update(np.zeros(3), np.array((1.0, -1.0, 1.0)), np.zeros(3), dt)
    # x pushed further positive and y further negative: frozen; z free.
    assert rc.integral[0] == 0.0
    assert rc.integral[1] == 0.0
    assert rc.integral[2] > 0.0
    # The saturated axes may still unwind (move away from the saturation).
    for _ in range(10):
        rc.update(np.zeros(3), np.array((-1.0, 1.0, 0.0)), np.zeros(3), dt)
    assert rc.integral[0] < 0.0
    assert rc.integral[1] > 0.0
    # From the allocator's unallocated torque, as PX4 derives the flags.
    rc.reset_integral()
    rc.set_saturation_from_unallocated((0.0, 0.2, -0.2))
    for _ in range(10):
        rc.update(np.zeros(3), np.array((1.0, 1.0, -1.0)), np.zeros(3), dt)
    assert rc.integral[0] > 0.0 and rc.integral[1] == 0.0 and rc.integral[2] == 0.0


def test_rate_integrator_held_when_landed_and_rejects_nan():
    rc = RateControl()
    rc.update(np.zeros(3), np.ones(3), np.zeros(3), 0.004, landed=True)
    np.testing.assert_array_equal(rc.integral, 0.0)
    with pytest.raises(ValueError):
        rc.update(np.zeros(3), (0.0, math.nan, 0.0), np.zeros(3), 0.004)
    with pytest.raises(ValueError):
        rc.update(np.zeros(3), np.zeros(3), np.zeros(3), 0.0)


# --------------------------------------------------------------------------- position control


def tilt_of(q: np.ndarray) -> float:
    """Angle (rad) between body z of q and world down."""
    return math.acos(max(-1.0, min(1.0, float(matrix_from_quat(q)[2, 2]))))


@pytest.mark.parametrize("hover", [0.5, None])
def test_position_hold_gives_hover_thrust_and_level_attitude(airframe, hover):
    h = hover if hover is not None else hover_thrust(airframe)
    pc = PositionControl(PositionControlParams(hover_thrust=h))
    for _ in range(3):
        out = pc.update((1.0, 2.0, -3.0), np.zeros(3), 0.01, position_sp=(1.0, 2.0, -3.0), yaw_sp=0.7)
    assert out.thrust == pytest.approx(h, abs=1e-12)
    np.testing.assert_allclose(out.thrust_vector, (0.0, 0.0, -h), atol=1e-12)
    roll, pitch, yaw = euler_zyx_from_matrix(matrix_from_quat(out.q_d))
    assert abs(roll) < 1e-12 and abs(pitch) < 1e-12
    assert yaw == pytest.approx(0.7, abs=1e-12)
    np.testing.assert_allclose(pc.integral, 0.0, atol=1e-15)


def test_north_error_pitches_nose_down_and_thrust_points_north():
    pc = PositionControl()
    out = pc.update(np.zeros(3), np.zeros(3), 0.01, position_sp=(1.0, 0.0, 0.0), yaw_sp=0.0)
    roll, pitch, yaw = euler_zyx_from_matrix(matrix_from_quat(out.q_d))
    assert pitch < -1.0 * DEG  # nose down is negative pitch (FRD body, NED world)
    assert abs(roll) < 1e-9 and abs(yaw) < 1e-9
    r = matrix_from_quat(out.q_d)
    assert r[2, 0] > 0.0  # body x (the nose) has a downward component
    assert out.thrust_vector[0] > 0.0 and out.thrust_vector[2] < 0.0  # north and up
    assert abs(out.thrust_vector[1]) < 1e-12
    # Thrust along body -z of the attitude set-point.
    np.testing.assert_allclose(-r[:, 2] * out.thrust, out.thrust_vector, atol=1e-12)
    # Heading east (yaw 90 deg): the same northward tilt is now a roll to the left.
    out = PositionControl().update(np.zeros(3), np.zeros(3), 0.01, position_sp=(1.0, 0.0, 0.0), yaw_sp=math.pi / 2)
    roll, pitch, yaw = euler_zyx_from_matrix(matrix_from_quat(out.q_d))
    assert roll < -1.0 * DEG and abs(pitch) < 1e-9 and yaw == pytest.approx(math.pi / 2)


def test_east_error_rolls_right_and_climb_needs_more_thrust():
    out = PositionControl().update(np.zeros(3), np.zeros(3), 0.01, position_sp=(0.0, 1.0, 0.0), yaw_sp=0.0)
    roll, pitch, _ = euler_zyx_from_matrix(matrix_from_quat(out.q_d))
    assert roll > 1.0 * DEG and abs(pitch) < 1e-9
    assert out.thrust_vector[1] > 0.0
    up = PositionControl().update(np.zeros(3), np.zeros(3), 0.01, position_sp=(0.0, 0.0, -1.0), yaw_sp=0.0)
    down = PositionControl().update(np.zeros(3), np.zeros(3), 0.01, position_sp=(0.0, 0.0, 1.0), yaw_sp=0.0)
    assert up.thrust > 0.5 > down.thrust


@pytest.mark.parametrize("tilt_deg", [45.0, 20.0])
def test_tilt_and_thrust_limits_hold(tilt_deg):
    pc = PositionControl(PositionControlParams(tilt_max=tilt_deg * DEG))
    for sp in ((100.0, 0.0, 0.0), (-30.0, 70.0, -5.0), (0.0, 500.0, 50.0), (10.0, 10.0, -100.0)):
        out = pc.update(np.zeros(3), (0.0, -8.0, 0.0), 0.01, position_sp=sp, yaw_sp=0.3)
        assert tilt_of(out.q_d) <= tilt_deg * DEG + 1e-9
        assert 0.12 - 1e-12 <= out.thrust <= 1.0 + 1e-12
        # The velocity set-point respects MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN.
        assert math.hypot(*out.velocity_sp[0:2]) <= 12.0 + 1e-9
        assert -3.0 - 1e-12 <= out.velocity_sp[2] <= 1.5 + 1e-12
    # A pure horizontal demand reaches the limit exactly.
    out = PositionControl(PositionControlParams(tilt_max=tilt_deg * DEG)).update(
        np.zeros(3), np.zeros(3), 0.01, position_sp=(100.0, 0.0, 0.0), yaw_sp=0.0
    )
    assert tilt_of(out.q_d) == pytest.approx(tilt_deg * DEG, abs=1e-9)


def test_position_nan_setpoint_semantics():
    pc = PositionControl()
    # Velocity control only (PX4 offboard velocity): no position set-point needed.
    out = pc.update((5.0, 5.0, -2.0), np.zeros(3), 0.01, velocity_sp=(1.0, 0.0, 0.0), yaw_sp=0.0)
    assert out.thrust_vector[0] > 0.0
    np.testing.assert_allclose(out.velocity_sp, (1.0, 0.0, 0.0))
    # Horizontal position, vertical velocity.
    out = pc.update(
        np.zeros(3), np.zeros(3), 0.01, position_sp=(0.0, 0.0, NAN), velocity_sp=(NAN, NAN, -1.0), yaw_sp=0.0
    )
    assert out.velocity_sp[2] == pytest.approx(-1.0)
    with pytest.raises(ValueError, match="axis z"):
        pc.update(np.zeros(3), np.zeros(3), 0.01, position_sp=(0.0, 0.0, math.nan), yaw_sp=0.0)
    with pytest.raises(ValueError, match="x and y"):
        pc.update(np.zeros(3), np.zeros(3), 0.01, position_sp=(0.0, NAN, 0.0), velocity_sp=(NAN, 0.0, NAN), yaw_sp=0.0)
    with pytest.raises(ValueError):
        pc.update((0.0, math.nan, 0.0), np.zeros(3), 0.01, position_sp=np.zeros(3), yaw_sp=0.0)
    with pytest.raises(ValueError, match="current yaw"):
        pc.update(np.zeros(3), np.zeros(3), 0.01, position_sp=np.zeros(3))
    out = pc.update(np.zeros(3), np.zeros(3), 0.01, position_sp=np.zeros(3), yaw=1.2)
    assert out.yaw_sp == pytest.approx(1.2)


def test_velocity_integral_removes_steady_error_direction():
    # A constant velocity shortfall north builds a northward integral.
    pc = PositionControl()
    for _ in range(100):
        pc.update(np.zeros(3), np.zeros(3), 0.01, velocity_sp=(0.5, 0.0, 0.0), position_sp=(NAN, NAN, 0.0), yaw_sp=0.0)
    assert pc.integral[0] == pytest.approx(0.4 * 0.5 * 1.0, rel=1e-9)
    # Vertical integral is bounded by g (a light hover thrust keeps the thrust unsaturated).
    pc = PositionControl(PositionControlParams(hover_thrust=0.2))
    for _ in range(1000):
        out = pc.update(
            np.zeros(3), np.zeros(3), 0.01, velocity_sp=(0.0, 0.0, -1.0), position_sp=(0.0, 0.0, NAN), yaw_sp=0.0
        )
    assert out.thrust < 1.0
    assert pc.integral[2] == pytest.approx(-9.80665, abs=1e-12)


@pytest.mark.parametrize("vz_sp", [-3.0, 1.5])
def test_vertical_anti_windup_freezes_integral_at_thrust_limits(vz_sp):
    # Climb demand far beyond MPC_THR_MAX, or descent demand below MPC_THR_MIN: the vertical
    # integral must not wind up while the thrust sits on the limit.
    pc = PositionControl()
    v = (0.0, 0.0, 3.0) if vz_sp < 0 else (0.0, 0.0, -3.0)
    for _ in range(200):
        out = pc.update(np.zeros(3), v, 0.01, velocity_sp=(0.0, 0.0, vz_sp), position_sp=(0.0, 0.0, NAN), yaw_sp=0.0)
    assert out.thrust == pytest.approx(1.0 if vz_sp < 0 else 0.12)
    assert pc.integral[2] == 0.0


def test_horizontal_tracking_anti_windup_bounds_the_integral():
    # 10 m/s north demanded from rest: the acceleration asked (18 m/s^2) exceeds what the
    # 45-degree tilt can give (g), so the tracking anti-windup holds the integral near the
    # level at which the unsaturated part is consistent (about 0.8 m/s^2) instead of 0.4*10*t.
    pc = PositionControl()
    for _ in range(1000):
        out = pc.update(
            np.zeros(3), np.zeros(3), 0.01, velocity_sp=(10.0, 0.0, 0.0), position_sp=(NAN, NAN, 0.0), yaw_sp=0.0
        )
    assert tilt_of(out.q_d) == pytest.approx(math.pi / 4)
    assert 0.0 < pc.integral[0] < 2.0


def test_update_hover_thrust_keeps_thrust_continuous():
    a = PositionControl()
    b = PositionControl()
    for pc in (a, b):
        pc.update(np.zeros(3), np.zeros(3), 0.01, position_sp=np.zeros(3), yaw_sp=0.0)
    a.update_hover_thrust(0.6)
    b.set_hover_thrust(0.6)
    out_a = a.update(np.zeros(3), np.zeros(3), 0.01, position_sp=np.zeros(3), yaw_sp=0.0)
    out_b = b.update(np.zeros(3), np.zeros(3), 0.01, position_sp=np.zeros(3), yaw_sp=0.0)
    assert out_a.thrust == pytest.approx(0.5, abs=1e-12)  # the integral absorbed the change
    assert out_b.thrust == pytest.approx(0.6, abs=1e-12)  # a plain setter jumps


def test_body_z_to_attitude_and_thrust_to_attitude():
    rng = np.random.default_rng(11)
    for k in range(40):
        z = rng.normal(size=3)
        z[2] = (abs(z[2]) + 0.1) * (1.0 if k % 2 else -1.0)  # upright and inverted
        yaw = rng.uniform(-math.pi, math.pi)
        r = matrix_from_quat(body_z_to_attitude(z, yaw))
        np.testing.assert_allclose(r[:, 2], z / np.linalg.norm(z), atol=1e-12)
        # Heading: the nose's horizontal projection points along yaw, inverted or not.
        assert math.atan2(r[1, 0], r[0, 0]) == pytest.approx(yaw, abs=1e-9)
    q, t = thrust_to_attitude((0.0, 0.0, -0.5), 0.0)
    np.testing.assert_allclose(q, LEVEL, atol=1e-12)
    assert t == pytest.approx(0.5)


# --------------------------------------------------------------------------- cascade


def make_ref(r_d: np.ndarray, omega_d=(0.0, 0.0, 0.0)) -> SimpleNamespace:
    return SimpleNamespace(R_d=r_d, Omega_d=np.asarray(omega_d, float), dOmega_d=np.zeros(3))


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_cascade_torque_sign_and_scaling(airframe, axis):
    c = Px4Cascade(airframe)
    angles = [0.0, 0.0, 0.0]
    angles[axis] = 10.0 * DEG
    tau = c.update(np.eye(3), np.zeros(3), make_ref(matrix_from_euler_zyx(*angles)), 0.01)
    assert tau.shape == (3,)
    assert tau[axis] > 0.0
    np.testing.assert_allclose(np.delete(tau, axis), 0.0, atol=1e-12)
    np.testing.assert_allclose(tau, c.normalized_torque * torque_scale(airframe, "px4"))
    c_max = Px4Cascade(airframe, torque_scaling="max")
    tau_max = c_max.update(np.eye(3), np.zeros(3), make_ref(matrix_from_euler_zyx(*angles)), 0.01)
    np.testing.assert_allclose(tau_max, c.normalized_torque * torque_scale(airframe, "max"))


def test_cascade_feedforward_modes(airframe):
    yaw_ref = make_ref(np.eye(3), (0.0, 0.0, 0.5))
    # "yaw" (PX4): the reference yaw rate becomes the rate set-point; no error, no torque.
    c = Px4Cascade(airframe, feedforward="yaw")
    np.testing.assert_allclose(c.update(np.eye(3), (0.0, 0.0, 0.5), yaw_ref, 0.01), 0.0, atol=1e-12)
    np.testing.assert_allclose(c.rate_setpoint, (0.0, 0.0, 0.5), atol=1e-12)
    # "none": the same motion is braked.
    c = Px4Cascade(airframe, feedforward="none")
    assert c.update(np.eye(3), (0.0, 0.0, 0.5), yaw_ref, 0.01)[2] < 0.0
    # "body": a reference roll rate is fed; "yaw" ignores it (world-z component 0).
    roll_ref = make_ref(np.eye(3), (0.3, 0.0, 0.0))
    c = Px4Cascade(airframe, feedforward="body")
    c.update(np.eye(3), np.zeros(3), roll_ref, 0.01)
    np.testing.assert_allclose(c.rate_setpoint, (0.3, 0.0, 0.0), atol=1e-12)
    c = Px4Cascade(airframe, feedforward="yaw")
    c.update(np.eye(3), np.zeros(3), roll_ref, 0.01)
    np.testing.assert_allclose(c.rate_setpoint, 0.0, atol=1e-12)
    # "body" with the vehicle off the reference: the feed-forward is Q^T Omega_d = R^T R_d Omega_d.
    r, r_d = matrix_from_euler_zyx(0.2, -0.1, 0.5), matrix_from_euler_zyx(-0.1, 0.2, 0.1)
    w_d = np.array((0.3, -0.2, 0.4))
    with_ff, without = Px4Cascade(airframe, feedforward="body"), Px4Cascade(airframe, feedforward="none")
    with_ff.update(r, np.zeros(3), make_ref(r_d, w_d), 0.01)
    without.update(r, np.zeros(3), make_ref(r_d, w_d), 0.01)
    np.testing.assert_allclose(with_ff.rate_setpoint - without.rate_setpoint, r.T @ r_d @ w_d, atol=1e-12)
    # Tilted reference: "yaw" feeds the world-z part of R_d Omega_d, re-expressed in body axes.
    r_d = matrix_from_euler_zyx(0.0, 30.0 * DEG, 0.0)
    w_d = np.array((0.3, 0.0, 0.2))
    c = Px4Cascade(airframe, feedforward="yaw")
    c.update(r_d, w_d, make_ref(r_d, w_d), 0.01)
    yawspeed = float((r_d @ w_d)[2])
    np.testing.assert_allclose(c.rate_setpoint, r_d.T @ np.array((0.0, 0.0, yawspeed)), atol=1e-12)


def test_cascade_saturation_flag_freezes_integral(airframe):
    ref = make_ref(matrix_from_euler_zyx(10 * DEG, -10 * DEG, 10 * DEG))
    c = Px4Cascade(airframe)
    c.update(np.eye(3), np.zeros(3), ref, 0.01)  # establishes the output direction
    integral_after_first = c.rate.integral
    for _ in range(20):
        c.update(np.eye(3), np.zeros(3), ref, 0.01, saturated=True)
    # The error keeps pushing the way the saturated output already points: frozen.
    np.testing.assert_allclose(c.rate.integral, integral_after_first, atol=1e-15)
    for _ in range(20):
        c.update(np.eye(3), np.zeros(3), ref, 0.01, saturated=False)
    assert np.all(np.abs(c.rate.integral) > np.abs(integral_after_first))
    # Unallocated-torque form: only the flagged axis freezes.
    c.reset()
    for _ in range(20):
        c.update(np.eye(3), np.zeros(3), ref, 0.01, saturated=np.array((0.5, 0.0, 0.0)))
    assert c.rate.integral[0] == 0.0 and c.rate.integral[1] < 0.0 and c.rate.integral[2] > 0.0


def test_cascade_rejects_bad_input(airframe):
    c = Px4Cascade(airframe)
    ref = make_ref(np.eye(3))
    with pytest.raises(ValueError):
        c.update(np.eye(3), (0.0, math.nan, 0.0), ref, 0.01)
    with pytest.raises(ValueError):
        c.update(np.eye(3) * 2.0, np.zeros(3), ref, 0.01)
    with pytest.raises(ValueError):
        c.update(np.diag((1.0, 1.0, -1.0)), np.zeros(3), ref, 0.01)
    with pytest.raises(ValueError):
        c.update(np.eye(3), np.zeros(3), make_ref(np.full((3, 3), math.nan)), 0.01)
    with pytest.raises(ValueError):
        c.update(np.eye(3), np.zeros(3), ref, -0.01)


def simulate(cascade, r0, dt, t_end, disturbance=None, r_d=None):
    """Rigid-body attitude: J dW/dt = (J W) x W + tau + D, RK4 on W with tau held over the
    step, R advanced by exp of the mean rate (exp-Euler). Returns (times, error angles deg)."""
    disturbance = np.zeros(3) if disturbance is None else disturbance
    r_d = np.eye(3) if r_d is None else r_d
    j_inv = np.linalg.inv(J_PAPER)
    r, w = r0.copy(), np.zeros(3)
    ref = make_ref(r_d)
    errors = []
    n = int(round(t_end / dt))
    for _ in range(n):
        tau = cascade.update(r, w, ref, dt)

        def f(om):
            return j_inv @ (np.cross(J_PAPER @ om, om) + tau + disturbance)

        k1 = f(w)
        k2 = f(w + 0.5 * dt * k1)
        k3 = f(w + 0.5 * dt * k2)
        k4 = f(w + dt * k3)
        w_next = w + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        r = r @ exp(0.5 * dt * (w + w_next))
        w = w_next
        errors.append(math.degrees(angle(r_d.T @ r)))
    return np.arange(1, n + 1) * dt, np.array(errors)


@pytest.mark.parametrize(
    "axis",
    [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, -1.0, 1.0)],
    ids=["roll", "pitch", "yaw", "mixed"],
)
@pytest.mark.parametrize("dt", [0.01, 0.004])
def test_cascade_closed_loop_converges_from_30_degrees(airframe, axis, dt):
    a = np.array(axis) / np.linalg.norm(axis)
    t, err = simulate(Px4Cascade(airframe), exp(a * 30.0 * DEG), dt, 3.0)
    assert err[0] > 25.0
    assert err[-1] < 1.0
    # Converged, not passing through: below 1 degree for the whole last second.
    assert np.max(err[t > 2.0]) < 1.0


def test_cascade_integral_rejects_constant_disturbance(airframe):
    # The paper-helix constant disturbance torque (N m); the rate integrator cancels it.
    d = np.array((0.10, -0.06, 0.04))
    t, err = simulate(Px4Cascade(airframe), exp(np.array((0.0, 0.0, 0.0))), 0.01, 8.0, disturbance=d)
    assert np.max(err) > 0.2  # the disturbance does push the vehicle off
    assert err[-1] < 0.1 * np.max(err)
    # Without the integrator the error stays.
    no_i = Px4Cascade(airframe, rate_gains=RateGains(i=(0.0, 0.0, 0.0)))
    _, err_no_i = simulate(no_i, np.eye(3), 0.01, 8.0, disturbance=d)
    assert err_no_i[-1] > 5.0 * err[-1]
