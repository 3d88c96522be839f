"""Position loop (signs in NED, hover equilibrium, limits) and the attitude reference (FD and flatness)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.attitude_reference import (
    AnalyticAttitudeReference,
    AttitudeReference,
    FiniteDifferenceAttitudeReference,
    TumblingAttitude,
    flat_attitude,
)
from companion.control.position import PositionController, heading_frame
from companion.control.reference import FigureEight, Helix, Hover, ReferenceSample, Step
from geopid.so3 import angle, euler_zyx_from_matrix, exp, log, matrix_from_euler_zyx

M, G = 4.34, 9.81
E3 = np.array([0.0, 0.0, 1.0])


def pc(**kw: float) -> PositionController:
    return PositionController(M, G, **kw)  # type: ignore[arg-type]


def hover_sample(p: tuple[float, float, float] = (0.0, 0.0, -2.0), yaw: float = 0.0) -> ReferenceSample:
    return Hover(p, yaw).sample(0.0)


def is_rotation(r: np.ndarray) -> bool:
    return bool(np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.linalg.det(r) > 0)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
def test_hover_equilibrium(yaw: float) -> None:
    ref = hover_sample(yaw=yaw)
    R = matrix_from_euler_zyx(0.0, 0.0, yaw)
    out = pc().update(ref.position, (0, 0, 0), R, ref)
    assert out.thrust == pytest.approx(M * G, rel=1e-12)
    assert np.allclose(out.R_d, R, atol=1e-12)  # level with the heading
    assert np.allclose(out.b3_d, E3) and np.allclose(out.force, -M * G * E3)  # thrust force points up (-z)
    assert not out.saturated.any


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_position_error_gives_force_toward_the_reference(axis: int, sign: float) -> None:
    """North of the reference -> force to the south (NED signs; also east/down)."""
    ref = hover_sample()
    p = ref.position.copy()
    p[axis] += sign * 0.5
    c = pc()
    out = c.update(p, (0, 0, 0), np.eye(3), ref)
    net = out.force + M * G * E3  # thrust force plus gravity
    assert np.sign(net[axis]) == -sign and abs(net[axis]) == pytest.approx(17.0 * 0.5, rel=1e-9)
    # the same from the actual closed loop with R = R_d: m dv/dt = m g e3 - f R_d e3
    accel = G * E3 - out.thrust / M * out.R_d @ E3
    assert np.sign(accel[axis]) == -sign
    # and a velocity error is damped: moving north -> force south
    v = np.zeros(3)
    v[axis] = sign
    out = c.update(ref.position, v, np.eye(3), ref)
    assert np.sign((out.force + M * G * E3)[axis]) == -sign


def test_feedforward_acceleration_sign() -> None:
    """Desired acceleration north with zero errors -> net force m a_d (north)."""
    ref = Step((0, 0, -2), 0.0, (1.0, 0, 0), 0.0, 0.0, 2.0).sample(0.4)
    out = pc().update(ref.position, ref.velocity, np.eye(3), ref)
    assert np.allclose(out.force + M * G * E3, M * ref.acceleration, atol=1e-9)


def test_thrust_is_the_paper_projection_on_the_current_body_axis() -> None:
    """f = e3^T R^T A (paper): a tilted vehicle gets the projection, not |A|."""
    ref = hover_sample()
    R = exp(np.array([0.3, 0.0, 0.0]))
    out = pc().update(ref.position, (0, 0, 0), R, ref)
    assert out.thrust == pytest.approx(M * G * math.cos(0.3), rel=1e-12)


def test_point_mass_with_ideal_attitude_converges_on_the_helix() -> None:
    """Closed loop m dv/dt = m g e3 - f R e3 with R = R_d tracks the helix (sign and feedforward)."""
    ref = Helix(1.0, 10.0, 0.2, -2.0)
    c = pc()
    h = 0.002
    p, v = np.array([0.0, 0.0, -2.0]), np.zeros(3)
    errs = []
    for k in range(int(15 / h)):
        s = ref.sample(k * h)
        out = c.update(p, v, np.eye(3), s)
        out = c.update(p, v, out.R_d, s)  # R = R_d: the attitude loop is perfect
        a = G * E3 - out.thrust / M * (out.R_d @ E3)
        v = v + h * a
        p = p + h * v
        errs.append(np.linalg.norm(p - s.position))
    assert errs[0] == pytest.approx(1.0, abs=0.01)
    assert max(errs[-500:]) < 3e-3  # residual: the O(h) error of semi-implicit Euler (1.5 mm at h = 2 ms)


def test_tilt_limit() -> None:
    ref = hover_sample()
    c = pc(max_tilt_deg=30.0)
    out = c.update(ref.position + np.array([-10.0, 0, 0]), (0, 0, 0), np.eye(3), ref)
    tilt = math.degrees(math.acos(float(out.b3_d @ E3)))
    assert tilt == pytest.approx(30.0, abs=1e-9) and out.saturated.tilt
    assert out.b3_d[0] < 0  # tilted so that thrust pushes north (toward the reference)
    assert out.force[2] == pytest.approx(-M * G)  # the vertical part is kept
    small = c.update(ref.position + np.array([-0.1, 0, 0]), (0, 0, 0), np.eye(3), ref)
    assert not small.saturated.tilt


def test_thrust_limits_and_downward_demand() -> None:
    ref = hover_sample()
    c = pc(min_thrust=5.0, max_thrust=50.0)
    up = c.update(ref.position + np.array([0, 0, 10.0]), (0, 0, 0), np.eye(3), ref)  # 10 m too low
    assert up.thrust == 50.0 and up.saturated.thrust_high
    down = c.update(ref.position + np.array([0, 0, -10.0]), (0, 0, 0), np.eye(3), ref)  # 10 m too high
    # A points up (demands more than free fall): thrust at the minimum, b3_d stays level
    assert down.A[2] < 0 and down.thrust == 5.0 and down.saturated.thrust_low and np.allclose(down.b3_d, E3)
    assert is_rotation(down.R_d)


def test_bad_state_refused() -> None:
    ref = hover_sample()
    with pytest.raises(ValueError, match="non-finite"):
        pc().update((math.nan, 0, 0), (0, 0, 0), np.eye(3), ref)
    with pytest.raises(ValueError, match="expected position"):
        pc().update((0, 0), (0, 0, 0), np.eye(3), ref)


@pytest.mark.parametrize(
    "bad", [dict(max_tilt_deg=90.0), dict(min_thrust=10.0, max_thrust=5.0), dict(P=-1.0), dict(L_v=[1, 2])]
)
def test_bad_gains_refused(bad: dict) -> None:
    with pytest.raises(ValueError):
        pc(**bad)


def test_heading_frame() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        b3 = rng.normal(size=3) * 0.3 + E3
        b3 /= np.linalg.norm(b3)
        yaw = rng.uniform(-math.pi, math.pi)
        R = heading_frame(b3, yaw)
        assert is_rotation(R) and np.allclose(R[:, 2], b3)
        # b1 is the projection of (cos, sin, 0) on the plane normal to b3 (Lee 2010)
        b1c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        proj = b1c - (b1c @ b3) * b3
        assert np.allclose(R[:, 0], proj / np.linalg.norm(proj))
    assert euler_zyx_from_matrix(heading_frame(E3, 1.2))[2] == pytest.approx(1.2)
    with pytest.raises(ValueError, match="parallel"):
        heading_frame(np.array([1.0, 0, 0]), 0.0)


# ------------------------------------------------------------------ attitude reference


def test_fd_attitude_reference_index_and_lag() -> None:
    """Omega_d,k = log(R_d,k-1^T R_d,k)/h: exact for a constant rate; dOmega_d starts at tick 2."""
    w = np.array([0.3, -0.2, 1.1])
    h = 0.01
    fd = FiniteDifferenceAttitudeReference(h)
    outs = [fd.update(exp(w * k * h)) for k in range(5)]
    assert np.allclose(outs[0].Omega_d, 0) and np.allclose(outs[0].dOmega_d, 0)
    assert np.allclose(outs[1].Omega_d, w) and np.allclose(outs[1].dOmega_d, 0)  # no spike at tick 1
    for o in outs[2:]:
        assert np.allclose(o.Omega_d, w, atol=1e-12) and np.allclose(o.dOmega_d, 0, atol=1e-9)
    fd.reset()
    assert np.allclose(fd.update(np.eye(3)).Omega_d, 0)
    with pytest.raises(ValueError):
        FiniteDifferenceAttitudeReference(0.0)
    with pytest.raises(ValueError):
        fd.update(np.eye(2))


def test_tumbling_attitude_is_consistent() -> None:
    tum = TumblingAttitude(
        spin_axis=(0.2, 0.3, 1.0), spin_rate=2.0, nod_axis=(1, 0.5, 0), nod_amplitude=1.2, nod_rate=1.7
    )
    eps = 1e-5
    for t in np.linspace(0.1, 9.0, 17):
        a, b, c = tum.sample(t - eps), tum.sample(t), tum.sample(t + eps)
        om = log(a.R_d.T @ c.R_d) / (2 * eps)  # central difference in the body frame
        assert np.allclose(om, b.Omega_d, atol=1e-6)
        assert np.allclose((c.Omega_d - a.Omega_d) / (2 * eps), b.dOmega_d, atol=1e-5)


@pytest.mark.parametrize("h", [0.01, 0.005, 0.0025])
def test_fd_matches_analytic_within_order_h(h: float) -> None:
    """On R_d from the flat outputs (zero position error), FD -> analytic as O(h); analytic at t_k - h/2 as O(h^2)."""
    ref = FigureEight((0, 0, -2), 2.0, 6.0)
    m_ff = AnalyticAttitudeReference(M, G, 17.0, 14.0, mode="feedforward")
    fd = FiniteDifferenceAttitudeReference(h)
    err_om, err_dom, err_mid = 0.0, 0.0, 0.0
    for k in range(int(3.0 / h)):
        s = ref.sample(k * h)
        an = m_ff.update(s, A=None)  # type: ignore[arg-type]
        f = fd.update(an.R_d)
        if k >= 2:
            err_om = max(err_om, float(np.max(np.abs(f.Omega_d - an.Omega_d))))
            err_dom = max(err_dom, float(np.max(np.abs(f.dOmega_d - an.dOmega_d))))
            mid = m_ff.update(ref.sample((k - 0.5) * h), A=None)  # type: ignore[arg-type]
            err_mid = max(err_mid, float(np.max(np.abs(f.Omega_d - mid.Omega_d))))
    # measured: err_om ~ 2.9 h, err_dom ~ 52 h (|d^2 Omega_d/dt^2| ~ 50 rad/s^3 on this figure eight)
    assert err_om < 4.0 * h and err_dom < 80.0 * h
    assert err_mid < 40.0 * h * h  # half-step lag: the FD is the mid-point rate
    test_fd_matches_analytic_within_order_h.errs = getattr(test_fd_matches_analytic_within_order_h, "errs", {})  # type: ignore[attr-defined]
    test_fd_matches_analytic_within_order_h.errs[h] = err_om  # type: ignore[attr-defined]
    if len(test_fd_matches_analytic_within_order_h.errs) == 3:  # type: ignore[attr-defined]
        e = test_fd_matches_analytic_within_order_h.errs  # type: ignore[attr-defined]
        assert e[0.01] / e[0.0025] == pytest.approx(4.0, rel=0.2)  # first order


def test_flat_attitude_matches_numerical_derivatives() -> None:
    """flat_attitude's Omega_d, dOmega_d are the derivatives of its own R_d(t) (chain rule check)."""

    def A_of(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = 1.3
        A = np.array([3 * math.sin(w * t), -2 * math.cos(2 * w * t), 40 + 5 * math.sin(w * t)])
        dA = np.array([3 * w * math.cos(w * t), 4 * w * math.sin(2 * w * t), 5 * w * math.cos(w * t)])
        ddA = np.array([-3 * w * w * math.sin(w * t), 8 * w * w * math.cos(2 * w * t), -5 * w * w * math.sin(w * t)])
        return A, dA, ddA

    def yaw_of(t: float) -> tuple[float, float, float]:
        return 0.4 * t + 0.5 * math.sin(t), 0.4 + 0.5 * math.cos(t), -0.5 * math.sin(t)

    def at(t: float) -> AttitudeReference:
        return flat_attitude(*A_of(t), *yaw_of(t))

    eps = 1e-5
    for t in np.linspace(0, 6, 13):
        a, b, c = at(t - eps), at(t), at(t + eps)
        assert is_rotation(b.R_d) and np.allclose(b.R_d[:, 2], A_of(t)[0] / np.linalg.norm(A_of(t)[0]))
        assert np.allclose(log(a.R_d.T @ c.R_d) / (2 * eps), b.Omega_d, atol=1e-6)
        assert np.allclose((c.Omega_d - a.Omega_d) / (2 * eps), b.dOmega_d, atol=1e-5)
        # same R_d as the position loop's construction
        assert np.allclose(b.R_d, heading_frame(b.R_d[:, 2], yaw_of(t)[0]), atol=1e-12)


def test_analytic_feedback_mode_on_a_model_trajectory() -> None:
    """'feedback' mode differentiates A through the model: compare with FD of R_d along a simulated flight.

    Translational dynamics m dv/dt = m g e3 - f R e3 with f = e3^T R^T A (the paper's law)
    integrated by RK4 under a prescribed wobbling attitude R(t) with known body rate.
    """
    ref = Helix(1.0, 8.0, 0.3, -2.0)
    c = pc()
    an = AnalyticAttitudeReference(M, G, 17.0, 14.0, mode="feedback")
    tum = TumblingAttitude(spin_axis=(0, 0, 1), spin_rate=0.5, nod_axis=(1, 1, 0), nod_amplitude=0.15, nod_rate=2.0)

    def deriv(t: float, x: np.ndarray) -> np.ndarray:
        p, v = x[:3], x[3:]
        R = tum.sample(t).R_d
        A = c.demand(p, v, ref.sample(t))
        f = float(R[:, 2] @ A)
        return np.concatenate((v, G * E3 - f / M * R[:, 2]))

    h = 1e-3
    x = np.array([0.3, -0.5, -1.5, 0.2, 0.0, -0.1])
    xs = []
    for k in range(2001):
        xs.append(x.copy())
        t = k * h
        k1 = deriv(t, x)
        k2 = deriv(t + h / 2, x + h / 2 * k1)
        k3 = deriv(t + h / 2, x + h / 2 * k2)
        k4 = deriv(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def rd(k: int) -> tuple[AttitudeReference, np.ndarray]:
        t = k * h
        s = ref.sample(t)
        att = tum.sample(t)
        out = c.update(xs[k][:3], xs[k][3:], att.R_d, s)
        a = an.update(s, out.A, R=att.R_d, omega=att.Omega_d, velocity=xs[k][3:], thrust=out.thrust)
        assert np.allclose(a.R_d, out.R_d, atol=1e-12)
        return a, out.R_d

    for k in range(100, 1900, 150):
        (am, Rm), (a0, _), (ap, Rp) = rd(k - 1), rd(k), rd(k + 1)
        om_fd = log(Rm.T @ Rp) / (2 * h)
        dom_fd = (ap.Omega_d - am.Omega_d) / (2 * h)
        assert np.allclose(om_fd, a0.Omega_d, atol=1e-5), (k, om_fd, a0.Omega_d)
        assert np.allclose(dom_fd, a0.dOmega_d, atol=1e-3), (k, dom_fd, a0.dOmega_d)
    # the feedback terms matter here: feed-forward alone is visibly different
    ff = AnalyticAttitudeReference(M, G, 17.0, 14.0, mode="feedforward").update(ref.sample(0.1), None)  # type: ignore[arg-type]
    assert angle(ff.R_d.T @ rd(100)[1]) > 0.01


def test_analytic_feedback_needs_state() -> None:
    an = AnalyticAttitudeReference(M, G, 17.0, 14.0)
    with pytest.raises(ValueError, match="needs A, R"):
        an.update(hover_sample(), M * G * E3)
    with pytest.raises(ValueError, match="mode"):
        AnalyticAttitudeReference(M, G, 17.0, 14.0, mode="magic")
