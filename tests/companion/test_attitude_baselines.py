"""Baselines behind the attitude interface: the ZYX Euler PID (wrapped / unwrapped yaw error),
the PX4 cascade adapter, and the factory over every controller name."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.attitude import (
    CONTROLLER_NAMES,
    AttitudeController,
    AttitudeReference,
    EulerPID,
    GeometricPID,
    Px4CascadeAttitude,
    make_attitude_controller,
)
from geopid.scenario import load_scenario
from geopid.so3 import angle, euler_zyx_from_matrix, exp, matrix_from_euler_zyx
from mixer.airframe import default_airframe
from sim_bridge.plant import Quadrotor

AF = default_airframe()
SC = load_scenario("paper-helix")
G = SC.control.attitude_gains
DT = 0.004  # 250 Hz control
SUB = 4  # plant substeps per control step


def fly(ctrl: AttitudeController, R0: np.ndarray, ref_fn, T: float) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """Attitude loop alone on the plant (gravity cancelled: thrust m g, no ground), 250 Hz."""
    quad = Quadrotor(AF, integrator="paper", ground=False)
    s = quad.initial_state(position=(0.0, 0.0, -100.0), R=R0)
    err, yaw, tau_max = [], [], []
    for k in range(int(round(T / DT))):
        tau = ctrl.update(s.R, s.omega, ref_fn(k * DT), DT)
        for _ in range(SUB):
            s = quad.step_wrench(s, AF.weight, tau, DT / SUB)
        err.append(math.degrees(angle(ref_fn((k + 1) * DT).R_d.T @ s.R)))
        yaw.append(euler_zyx_from_matrix(s.R)[2])
        tau_max.append(float(np.max(np.abs(tau))))
    return {"err": np.array(err), "yaw": np.array(yaw), "tau_max": np.array(tau_max)}


# --------------------------------------------------------------------------
# Euler PID
# --------------------------------------------------------------------------


def closed_loop_jacobian(ctrl, integ_dim: int = 3) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Jacobian at hover of the continuous closed loop in (x, Omega, integrator), R = exp(x^).

    dx/dt = Omega to first order at x = 0; J dOmega/dt = (J Omega) x Omega + tau.
    """
    J = AF.inertia
    J_inv = np.linalg.inv(J)
    ref = AttitudeReference.constant(np.eye(3))

    def f(z: np.ndarray) -> np.ndarray:
        x, W, I = z[:3], z[3:6], z[6:9]
        tau, dI = ctrl.evaluate(exp(x), W, ref, I)
        return np.concatenate((W, J_inv @ (np.cross(J @ W, W) + tau), dI))

    eps = 1e-6
    cols = []
    for i in range(9):
        dz = np.zeros(9)
        dz[i] = eps
        cols.append((f(dz) - f(-dz)) / (2 * eps))
    jac = np.array(cols).T
    jac[:3, :] = np.hstack((np.zeros((3, 3)), np.eye(3), np.zeros((3, 3))))  # exact kinematics row
    return jac


def test_euler_gains_match_geometric_linearisation() -> None:
    """The matched Euler PID has the same hover closed-loop eigenvalues as the geometric PID."""
    geo = GeometricPID(AF.inertia, G.K, G.k_P, G.k_D, G.k_I)
    eul = EulerPID.matched_to_geometric(AF.inertia, G.K, G.k_P, G.k_D, G.k_I)
    ev_g = np.sort_complex(np.linalg.eigvals(closed_loop_jacobian(geo)))
    ev_e = np.sort_complex(np.linalg.eigvals(closed_loop_jacobian(eul)))
    assert np.allclose(ev_g, ev_e, rtol=1e-5, atol=1e-6)
    assert np.all(ev_g.real < 0.0)
    # the documented numbers (roll axis): Kd = k_D/J, Kp = (k_P c + k_I k_D/J)/J, Ki = k_I k_P c/J^2
    jx, c = AF.inertia[0, 0], G.K[1] + G.K[2]
    assert eul.Kd[0] == pytest.approx(G.k_D / jx)
    assert eul.Kp[0] == pytest.approx((G.k_P * c + G.k_I * G.k_D / jx) / jx)
    assert eul.Ki[0] == pytest.approx(G.k_I * G.k_P * c / jx**2)


def seam_step(name: str) -> dict[str, np.ndarray]:
    """Hover reference at yaw -179 deg, start at rest at yaw +179 deg: 2 deg apart across the seam."""
    ctrl = make_attitude_controller(SC.control, AF, name=name)
    ref = AttitudeReference.constant(matrix_from_euler_zyx(0.0, 0.0, math.radians(-179.0)))
    return fly(ctrl, matrix_from_euler_zyx(0.0, 0.0, math.radians(179.0)), lambda t: ref, 4.0)


def test_euler_wrapped_crosses_seam_the_short_way() -> None:
    out = seam_step("euler_pid")
    travel = math.degrees(np.unwrap(out["yaw"])[-1] - out["yaw"][0])
    assert travel == pytest.approx(2.0, abs=0.1)
    assert np.min(np.abs(out["yaw"])) > math.radians(175.0)  # never left the neighbourhood of 180
    assert np.all(out["err"][int(1.0 / DT) :] < 0.1)


def test_euler_unwrapped_goes_the_long_way_round() -> None:
    """e_yaw = psi_d - psi = -358 deg: the vehicle yaws through 0 deg, and (the target being 1 deg
    from the seam) overshoots across the seam again and spins up -- it does not settle."""
    out = seam_step("euler_pid_unwrapped")
    yaw_u = np.unwrap(out["yaw"])
    first_second = slice(0, int(1.0 / DT))
    assert np.min(np.abs(out["yaw"][first_second])) < math.radians(5.0)  # passed yaw ~ 0: the long way
    assert math.degrees(yaw_u[int(1.0 / DT)] - yaw_u[0]) < -300.0
    assert np.max(out["err"][-int(1.0 / DT) :]) > 30.0  # still far off after 3-4 s
    print(
        f"unwrapped: yaw travel in 4 s {math.degrees(yaw_u[-1] - yaw_u[0]):.0f} deg, "
        f"max |tau| {np.max(out['tau_max']):.0f} N m"
    )


def test_euler_moving_heading_across_seam() -> None:
    """Helix-like heading psi_d = 2.5 + w t (w = 2 pi / 10 rad/s) crosses +-pi at t ~ 1.02 s:
    the wrapped PID tracks it; the unwrapped one takes a -360 deg error kick at the crossing."""
    w = 2.0 * math.pi / 10.0

    def ref_fn(t: float) -> AttitudeReference:
        return AttitudeReference(matrix_from_euler_zyx(0.0, 0.0, 2.5 + w * t), np.array([0.0, 0.0, w]), np.zeros(3))

    res = {}
    for name in ("euler_pid", "euler_pid_unwrapped", "geometric_pid"):
        out = fly(make_attitude_controller(SC.control, AF, name=name), ref_fn(0.0).R_d, ref_fn, 3.0)
        res[name] = float(np.max(out["err"][int(0.5 / DT) :]))
    assert res["euler_pid"] < 1.0 and res["geometric_pid"] < 1.0
    assert res["euler_pid_unwrapped"] > 5.0
    print(f"moving heading across the seam, max error after 0.5 s (deg): {res}")


def test_euler_pid_gimbal_lock_is_finite_and_inputs_checked() -> None:
    c = EulerPID.matched_to_geometric(AF.inertia, G.K, G.k_P, G.k_D, G.k_I)
    ref = AttitudeReference.constant(np.eye(3))
    tau = c.update(matrix_from_euler_zyx(0.1, math.pi / 2, 0.2), np.array([0.1, 0.2, 0.3]), ref, DT)
    assert np.all(np.isfinite(tau))
    with pytest.raises(ValueError, match=r"R: expected shape \(3, 3\)"):
        c.update(np.eye(2), np.zeros(3), ref, DT)
    with pytest.raises(ValueError, match="dt"):
        c.update(np.eye(3), np.zeros(3), ref, -1.0)
    with pytest.raises(ValueError, match="Kp"):
        EulerPID(AF.inertia, [1.0, -1.0, 1.0], [0.0] * 3, [1.0] * 3)
    with pytest.raises(ValueError, match="Lemma 1"):
        EulerPID.matched_to_geometric(AF.inertia, (1.0, 1.0, 1.0), 8.0, 2.5, 0.5)


def test_euler_pid_integral_freezes_when_saturated_and_resets() -> None:
    c = EulerPID.matched_to_geometric(AF.inertia, G.K, G.k_P, G.k_D, G.k_I)
    ref = AttitudeReference.constant(np.eye(3))
    R = matrix_from_euler_zyx(0.2, -0.1, 0.3)
    for _ in range(100):
        c.update(R, np.zeros(3), ref, DT, saturated=True)
    assert np.all(c.integral == 0.0)
    c.update(R, np.zeros(3), ref, DT)
    assert np.allclose(c.integral, DT * np.array([-0.2, 0.1, -0.3]), atol=1e-12)
    d = c.last
    assert d.controller == "euler_pid" and np.allclose(d.extra["euler"], [0.2, -0.1, 0.3])
    assert np.allclose(sum(d.terms.values()), d.tau)
    c.reset()
    assert np.all(c.integral == 0.0) and c.last is None


# --------------------------------------------------------------------------
# PX4 cascade adapter
# --------------------------------------------------------------------------


def test_px4_adapter_is_the_px4_cascade() -> None:
    """Same torques as geopid.px4.cascade.Px4Cascade called directly, on the same inputs."""
    from geopid.px4.cascade import Px4Cascade

    rng = np.random.default_rng(7)
    adapter = make_attitude_controller(SC.control, AF, name="px4_cascade")
    assert isinstance(adapter, Px4CascadeAttitude)
    direct = Px4Cascade(AF)
    for k in range(50):
        R = exp(rng.normal(scale=0.5, size=3))
        W = rng.normal(size=3)
        ref = AttitudeReference(exp(rng.normal(scale=0.5, size=3)), rng.normal(size=3), np.zeros(3))
        sat = bool(k % 7 == 0)
        assert np.array_equal(adapter.update(R, W, ref, DT, saturated=sat), direct.update(R, W, ref, DT, saturated=sat))
    d = adapter.last
    assert d.controller == "px4_cascade" and d.extra["rate_setpoint"].shape == (3,)
    assert np.allclose(d.Q, ref.R_d.T @ R) and d.angle_error == pytest.approx(angle(ref.R_d.T @ R))
    adapter.reset()
    assert np.all(adapter.integral == 0.0) and adapter.last is None
    with pytest.raises(ValueError, match="Airframe"):
        Px4CascadeAttitude(AF.inertia)


# --------------------------------------------------------------------------
# Every controller through the factory
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_factory_builds_each_and_each_regulates(name: str) -> None:
    """Each name builds, follows the Protocol, and brings a 30 deg tilt-and-yaw error below 1 deg in 3 s."""
    ctrl = make_attitude_controller(SC.control, AF, name=name)
    assert isinstance(ctrl, AttitudeController) and ctrl.name == name
    ref = AttitudeReference.constant(matrix_from_euler_zyx(0.0, 0.0, 0.5))
    R0 = ref.R_d @ exp(np.radians([20.0, -15.0, 15.0]))
    out = fly(ctrl, R0, lambda t: ref, 3.0)
    assert out["err"][-1] < 1.0, (name, out["err"][-1])
    assert ctrl.last is not None and ctrl.last.tau.shape == (3,)
    ctrl.reset()
    assert ctrl.last is None
