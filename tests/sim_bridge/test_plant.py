"""Single-vehicle plant: rotation integrators, translation, motors, disturbance, ground, input checks."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from geopid.so3 import exp, hat, vee
from mixer.airframe import default_airframe
from mixer.thrust_curve import command_to_thrust
from sim_bridge.plant import (
    LieGroupVariational,
    PaperExplicit,
    Quadrotor,
    SinusoidDisturbance,
    VehicleState,
    disturbance_from_table,
    make_rotation_integrator,
)

AF = default_airframe()
J = np.diag([0.0820, 0.0845, 0.1377])  # paper section 5.2
H = 0.01
ROOT = Path(__file__).resolve().parents[2]


def _invariants(state: VehicleState) -> tuple[float, np.ndarray, float]:
    """Kinetic energy (J), spatial angular momentum R J Omega (N m s), ||R^T R - I||_max."""
    w = state.omega
    return 0.5 * float(w @ J @ w), state.R @ (J @ w), float(np.max(np.abs(state.R.T @ state.R - np.eye(3))))


def _tumble(integrator: str, steps: int = 100_000) -> tuple[float, float, float]:
    """Torque-free tumbling from Omega0 = (1, 2, 3) rad/s through the whole plant (zero thrust, free fall)."""
    quad = Quadrotor(AF, integrator=integrator, ground=False)
    s = quad.initial_state((0.0, 0.0, -10.0), omega=(1.0, 2.0, 3.0))
    e0, l0, _ = _invariants(s)
    zero = np.zeros(3)
    for _ in range(steps):
        s = quad.step_wrench(s, 0.0, zero, H)
    e, l, ortho = _invariants(s)
    assert s.t == pytest.approx(steps * H)
    return abs(e - e0) / e0, float(np.linalg.norm(l - l0) / np.linalg.norm(l0)), ortho


# ---------------------------------------------------------------------------
# Rotation integrators
# ---------------------------------------------------------------------------


def test_tumbling_lgvi_conserves_energy_momentum_and_orthogonality() -> None:
    energy, momentum, ortho = _tumble("lgvi")
    assert energy < 1e-10
    assert momentum < 1e-10
    assert ortho < 1e-10


def test_tumbling_paper_scheme_conserves_momentum_not_energy() -> None:
    energy, momentum, ortho = _tumble("paper")
    assert momentum < 1e-10
    assert ortho < 1e-10
    # Measured: the explicit scheme's kinetic energy drifts by 51 % over
    # 1e5 steps (1000 s) of this tumble. The record: it is NOT conserved.
    assert energy > 0.25


def test_paper_step_is_the_papers_formula() -> None:
    """R1 = R F, J Omega1 = F^T J Omega + h tau, F = exp(h Omega^) (paper 5.1), against so3.exp."""
    rng = np.random.default_rng(3)
    integ = PaperExplicit(J)
    for _ in range(20):
        R = exp(rng.normal(size=3))
        w = rng.normal(size=3) * 3.0
        tau = rng.normal(size=3)
        R1, w1 = integ.step(R, w, tau, H)
        F = exp(H * w)
        np.testing.assert_allclose(R1, R @ F, rtol=0, atol=1e-15)
        np.testing.assert_allclose(J @ w1, F.T @ J @ w + H * tau, rtol=0, atol=1e-15)
    # Taylor branch (|h Omega| < 1e-3) and exact zero
    for w in (np.array([1e-4, -2e-4, 5e-5]), np.zeros(3)):
        R1, _ = integ.step(np.eye(3), w, np.zeros(3), H)
        np.testing.assert_allclose(R1, exp(H * w), rtol=0, atol=1e-16)


def test_lgvi_solves_the_implicit_equation_to_round_off() -> None:
    """h (J Omega)^ + h^2/2 tau^ = F J_d - J_d F^T, J_d = tr(J)/2 I - J (Lee et al. 2005, eq. 8)."""
    rng = np.random.default_rng(4)
    integ = LieGroupVariational(J)
    jd = 0.5 * np.trace(J) * np.eye(3) - J
    for scale in (0.0, 1.0, 10.0, 50.0):
        w = rng.normal(size=3) * scale
        tau = rng.normal(size=3)
        F, w1 = integ.step(np.eye(3), w, tau, H)
        lhs = H * hat(J @ w) + 0.5 * H * H * hat(tau)
        residual = np.max(np.abs(F @ jd - jd @ F.T - lhs))
        assert residual < 1e-16 * max(1.0, float(np.max(np.abs(lhs))) * 1e2)
        np.testing.assert_allclose(J @ w1, F.T @ (J @ w + 0.5 * H * tau) + 0.5 * H * tau, rtol=0, atol=1e-15)
        assert np.max(np.abs(F.T @ F - np.eye(3))) < 1e-15


def _reference_rotation(w0: np.ndarray, tau: np.ndarray, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time solution (scipy, rtol 1e-12) of dR/dt = R Omega^, J dOmega/dt = J Omega x Omega + tau."""

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        R, w = y[:9].reshape(3, 3), y[9:]
        return np.concatenate(((R @ hat(w)).ravel(), np.linalg.solve(J, np.cross(J @ w, w) + tau)))

    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate((np.eye(3).ravel(), w0)), rtol=1e-12, atol=1e-12)
    return sol.y[:9, -1].reshape(3, 3), sol.y[9:, -1]


@pytest.mark.parametrize(("name", "order"), [("paper", 1), ("lgvi", 2)])
def test_integrator_convergence_order_with_torque(name: str, order: int) -> None:
    """Constant body torque held over each step: the paper scheme is first order, the LGVI
    (torque split h/2 before and after the rotation, Lee et al. 2005 eq. 10) second order."""
    w0, tau, t_end = np.array([1.0, 2.0, 3.0]), np.array([0.05, -0.03, 0.02]), 1.0
    R_ref, w_ref = _reference_rotation(w0, tau, t_end)
    integ = make_rotation_integrator(name, J)
    errors = []
    for h in (0.01, 0.005):
        R, w = np.eye(3), w0.copy()
        for _ in range(round(t_end / h)):
            R, w = integ.step(R, w, tau, h)
        errors.append(np.linalg.norm(vee(R_ref.T @ R - R.T @ R_ref)) + np.linalg.norm(w - w_ref))
    ratio = errors[0] / errors[1]
    assert 2.0**order * 0.8 < ratio < 2.0**order * 1.25, (errors, ratio)


@pytest.mark.parametrize("name", ["paper", "lgvi"])
def test_full_inertia_matrix_is_the_diagonal_one_in_rotated_body_axes(name: str) -> None:
    """Body axes turned by Q: J' = Q J Q^T, R' = R Q^T, Omega' = Q Omega, tau' = Q tau give the same motion."""
    rng = np.random.default_rng(5)
    Q = exp(np.array([0.3, -0.5, 0.9]))
    diag, full = make_rotation_integrator(name, J), make_rotation_integrator(name, Q @ J @ Q.T)
    R, w, tau = exp(rng.normal(size=3)), rng.normal(size=3) * 3.0, rng.normal(size=3)
    Rd, wd = R, w
    Rf, wf = R @ Q.T, Q @ w
    for _ in range(50):
        Rd, wd = diag.step(Rd, wd, tau, H)
        Rf, wf = full.step(Rf, wf, Q @ tau, H)
    np.testing.assert_allclose(Rf, Rd @ Q.T, rtol=0, atol=1e-13)
    np.testing.assert_allclose(wf, Q @ wd, rtol=0, atol=1e-12)


def test_integrator_names_and_bad_inertia() -> None:
    assert Quadrotor(AF).integrator == "paper"
    assert Quadrotor(AF, integrator="lgvi").integrator == "lgvi"
    with pytest.raises(ValueError, match="integrator"):
        Quadrotor(AF, integrator="rk4")
    with pytest.raises(ValueError, match="positive definite"):
        PaperExplicit(np.diag([1.0, -1.0, 1.0]))


# ---------------------------------------------------------------------------
# Translation, motors, hover
# ---------------------------------------------------------------------------


def test_translation_is_semi_implicit_euler_with_thrust_along_minus_body_z() -> None:
    quad = Quadrotor(AF, ground=False)
    R = exp(np.array([0.2, -0.1, 0.7]))
    s = quad.initial_state((1.0, 2.0, -3.0), velocity=(0.5, -0.2, 0.1), R=R)
    f = 30.0
    s1 = quad.step_wrench(s, f, (0.0, 0.0, 0.0), H)
    a = np.array([0.0, 0.0, AF.gravity]) - f / AF.mass * R @ np.array([0.0, 0.0, 1.0])
    v1 = s.velocity + H * a
    np.testing.assert_allclose(s1.velocity, v1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(s1.position, s.position + H * v1, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(s1.motors, s.motors)  # carried over by step_wrench


@pytest.mark.parametrize("frame", ["quad_x", "hexa_x"])
@pytest.mark.parametrize("integrator", ["paper", "lgvi"])
@pytest.mark.parametrize("lag", [0.0, None])
def test_hover_commands_hold_position_for_10_s(frame: str, integrator: str, lag: float | None) -> None:
    af = default_airframe(frame)
    quad = Quadrotor(af, integrator=integrator, motor_time_constant=lag)
    assert quad.motor_time_constant == (0.0 if lag == 0.0 else af.motor_time_constant)
    u = quad.hover_commands()
    b = quad.effectiveness @ command_to_thrust(u, af.thr_mdl_fac)
    np.testing.assert_allclose(b, [0.0, 0.0, 0.0, 0.0, 0.0, -af.weight], rtol=0, atol=1e-12)
    s0 = quad.initial_state((1.0, -2.0, -5.0), yaw=0.4)  # in the air: motors start at hover
    s = s0
    for _ in range(1000):
        s = quad.step(s, u, H)
    assert np.max(np.abs(s.position - s0.position)) < 1e-9
    assert np.max(np.abs(s.velocity)) < 1e-9
    assert np.max(np.abs(s.omega)) < 1e-12
    np.testing.assert_allclose(s.R, s0.R, rtol=0, atol=1e-12)


def test_motor_lag_is_the_exact_first_order_response_and_impulse() -> None:
    """From rest, full command: t(s) = 1 - exp(-s/T); v_z = g T_end - (sum ct / m) * integral of t."""
    tau_m = 0.05
    quad = Quadrotor(AF, motor_time_constant=tau_m, ground=False)
    s = quad.initial_state((0.0, 0.0, -10.0), motors=np.zeros(4))
    steps = 37
    for _ in range(steps):
        s = quad.step(s, np.ones(4), H)
    t_end = steps * H
    np.testing.assert_allclose(s.motors, 1.0 - math.exp(-t_end / tau_m), rtol=0, atol=1e-14)
    impulse = t_end - tau_m * (1.0 - math.exp(-t_end / tau_m))  # integral of t(s) ds
    vz = AF.gravity * t_end - float(np.sum(AF.ct)) / AF.mass * impulse
    assert s.velocity[2] == pytest.approx(vz, abs=1e-12)


def test_commands_go_through_the_thrust_curve_and_are_clipped() -> None:
    quad = Quadrotor(AF, motor_time_constant=0.0)
    s = quad.initial_state((0.0, 0.0, -10.0))
    u = np.array([0.1, 0.35, 0.8, 1.0])
    np.testing.assert_allclose(quad.step(s, u, H).motors, command_to_thrust(u, AF.thr_mdl_fac), rtol=0, atol=1e-16)
    over = quad.step(s, [2.0, -1.0, 1.5, -0.3], H)
    clipped = quad.step(s, [1.0, 0.0, 1.0, 0.0], H)
    np.testing.assert_array_equal(over.motors, clipped.motors)
    np.testing.assert_array_equal(over.omega, clipped.omega)
    np.testing.assert_array_equal(over.velocity, clipped.velocity)


def test_step_is_pure_and_state_is_immutable() -> None:
    quad = Quadrotor(AF, integrator="lgvi", disturbance=SinusoidDisturbance(0.1, 0.05, 2.0, 0.3))
    s = quad.initial_state((0.0, 0.0, -3.0), omega=(0.3, -0.2, 0.1))
    u = quad.hover_commands() + np.array([0.01, -0.01, 0.02, 0.0])
    a, b = quad.step(s, u, H), quad.step(s, u, H)
    for name in ("position", "velocity", "R", "omega", "motors"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    with pytest.raises(ValueError):
        a.position[0] = 1.0  # read-only arrays
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.t = 3.0  # type: ignore[misc]


def test_initial_state_defaults() -> None:
    quad = Quadrotor(AF)
    air = quad.initial_state((0.0, 0.0, -1.0), yaw=math.pi / 2)
    np.testing.assert_allclose(air.R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)  # nose east
    np.testing.assert_allclose(air.motors, command_to_thrust(quad.hover_commands(), AF.thr_mdl_fac))
    ground = quad.initial_state()
    np.testing.assert_array_equal(ground.motors, np.zeros(4))


# ---------------------------------------------------------------------------
# Disturbance
# ---------------------------------------------------------------------------


def test_disturbance_matches_design_formula_from_scenario_table() -> None:
    table = tomllib.loads((ROOT / "geopid" / "scenario" / "scenarios" / "paper_helix.toml").read_text())["disturbance"]
    d = disturbance_from_table(table)
    assert isinstance(d, SinusoidDisturbance)
    c, a, p = np.array([0.10, -0.06, 0.04]), np.array([0.05, 0.05, 0.02]), np.array([0.0, math.pi / 2, math.pi / 4])
    for t in (0.0, 0.37, 1.0, 12.5, 29.99):
        np.testing.assert_allclose(d(t), c + a * np.sin(math.pi * t + p), rtol=0, atol=1e-15)
    assert d.bound == pytest.approx(float(np.linalg.norm(np.abs(c) + np.abs(a))))
    assert disturbance_from_table({"kind": "none"}) is None
    assert disturbance_from_table(None) is None
    with pytest.raises(ValueError, match="kind"):
        disturbance_from_table({"kind": "gust"})
    with pytest.raises(ValueError, match="unknown"):
        disturbance_from_table({"kind": "sinusoid", "amplitud": [1, 2, 3]})
    with pytest.raises(ValueError, match="finite"):
        SinusoidDisturbance(constant=[0.0, math.nan, 0.0])


def test_disturbance_is_a_body_torque_added_to_tau() -> None:
    """From rest, one paper step: J Omega_1 = h (tau + D(t_0)), in body axes (attitude yawed)."""
    d = SinusoidDisturbance([0.10, -0.06, 0.04], [0.05, 0.05, 0.02], math.pi, [0.0, math.pi / 2, math.pi / 4])
    quad = Quadrotor(AF, disturbance=d, ground=False)
    s = quad.initial_state((0.0, 0.0, -5.0), yaw=1.0, t=0.37)
    tau = np.array([0.01, 0.02, -0.03])
    s1 = quad.step_wrench(s, AF.weight, tau, H)
    np.testing.assert_allclose(J @ s1.omega, H * (tau + d(0.37)), rtol=0, atol=1e-16)
    # any callable (t, state) -> (3,)
    seen: list[float] = []

    def gust(t: float, state: VehicleState) -> np.ndarray:
        seen.append(t)
        return np.array([0.0, 0.0, 0.5 * state.position[2]])

    s2 = Quadrotor(AF, disturbance=gust, ground=False).step_wrench(s, AF.weight, np.zeros(3), H)
    assert seen == [0.37]
    np.testing.assert_allclose(J @ s2.omega, [0.0, 0.0, H * 0.5 * -5.0], rtol=0, atol=1e-16)
    bad = Quadrotor(AF, disturbance=lambda t, st: [math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="disturbance"):
        bad.step_wrench(s, AF.weight, np.zeros(3), H)


# ---------------------------------------------------------------------------
# Ground
# ---------------------------------------------------------------------------


def test_on_the_ground_below_weight_stays_at_z0() -> None:
    quad = Quadrotor(AF)
    s = quad.initial_state(yaw=0.7)  # z = 0, motors off
    # 90 % of hover thrust plus a roll/yaw imbalance: not enough to lift, and it must not spin up.
    u = quad.hover_commands() * 0.9 + np.array([0.03, -0.03, 0.02, -0.01])
    for _ in range(300):
        s = quad.step(s, u, H)
        assert s.position[2] == 0.0
    np.testing.assert_array_equal(s.position, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(s.velocity, np.zeros(3))
    np.testing.assert_array_equal(s.omega, np.zeros(3))
    np.testing.assert_allclose(s.R, exp(np.array([0.0, 0.0, 0.7])), atol=1e-15)  # level, heading kept


def test_lift_off_once_thrust_exceeds_weight() -> None:
    quad = Quadrotor(AF)  # with motor lag: spools up on the ground first
    s = quad.initial_state()
    u = quad.hover_commands() * 1.2
    zs = []
    for _ in range(100):
        s = quad.step(s, u, H)
        zs.append(float(s.position[2]))
    assert zs[0] == 0.0  # the motors start at zero thrust
    assert zs[-1] < -0.05  # climbing
    assert all(z <= 0.0 for z in zs)


def test_drop_from_1_m_ends_at_z0_not_below() -> None:
    quad = Quadrotor(AF, integrator="lgvi")
    s = quad.initial_state(
        (0.0, 0.0, -1.0), R=exp(np.array([0.2, 0.1, 0.5])), omega=(0.5, 0.0, 0.0), motors=np.zeros(4)
    )
    zero = np.zeros(4)
    for _ in range(200):
        s = quad.step(s, zero, H)
        assert s.position[2] <= 0.0
    assert s.position[2] == 0.0
    np.testing.assert_array_equal(s.velocity, np.zeros(3))
    np.testing.assert_array_equal(s.omega, np.zeros(3))
    assert s.R[2, 2] == 1.0  # rests level


def test_touchdown_under_power_does_not_penetrate() -> None:
    quad = Quadrotor(AF, ground=True)
    s = quad.initial_state((0.0, 0.0, -0.01), velocity=(1.0, 0.0, 3.0))
    s1 = quad.step_wrench(s, 1.5 * AF.weight, np.zeros(3), H)
    assert s1.position[2] == 0.0
    assert s1.velocity[2] == 0.0 and s1.velocity[0] == 1.0  # only the downward part is removed
    s2 = quad.step_wrench(s1, 1.5 * AF.weight, np.zeros(3), H)
    assert s2.position[2] < 0.0  # and it climbs away
    # without a ground model the same step goes below z = 0
    assert Quadrotor(AF, ground=False).step_wrench(s, 1.5 * AF.weight, np.zeros(3), H).position[2] > 0.0


# ---------------------------------------------------------------------------
# Invalid input
# ---------------------------------------------------------------------------


def test_invalid_inputs_raise_value_error() -> None:
    quad = Quadrotor(AF)
    s = quad.initial_state((0.0, 0.0, -1.0))
    u = quad.hover_commands()
    for bad_u in ([math.nan, 0.5, 0.5, 0.5], [0.5, math.inf, 0.5, 0.5], [0.5, 0.5, 0.5], np.ones((4, 1)), "abcd"):
        with pytest.raises(ValueError, match="commands"):
            quad.step(s, bad_u, H)  # type: ignore[arg-type]
    for bad_h in (0.0, -0.01, math.nan, math.inf, "x"):
        with pytest.raises(ValueError, match="step h"):
            quad.step(s, u, bad_h)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="step h"):
            quad.step_wrench(s, 40.0, np.zeros(3), bad_h)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="thrust"):
        quad.step_wrench(s, math.nan, np.zeros(3), H)
    with pytest.raises(ValueError, match="thrust/torque"):
        quad.step_wrench(s, 40.0, [0.0, math.inf, 0.0], H)
    with pytest.raises(ValueError, match="torque"):
        quad.step_wrench(s, 40.0, [0.0, 0.0], H)
    with pytest.raises(ValueError, match="state"):
        quad.step("not a state", u, H)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="motor_time_constant"):
        Quadrotor(AF, motor_time_constant=-0.1)


def test_non_finite_state_raises_value_error() -> None:
    quad = Quadrotor(AF)
    good = quad.initial_state((0.0, 0.0, -1.0))
    for name in ("position", "velocity", "omega"):
        bad = np.array([0.0, math.nan, 0.0])
        with pytest.raises(ValueError, match=name):
            dataclasses.replace(good, **{name: bad})
    with pytest.raises(ValueError, match="R"):
        dataclasses.replace(good, R=np.full((3, 3), math.inf))
    with pytest.raises(ValueError, match="rotation"):
        dataclasses.replace(good, R=np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="motors"):
        dataclasses.replace(good, motors=[0.5, 0.5, 1.5, 0.5])
    with pytest.raises(ValueError, match="t"):
        dataclasses.replace(good, t=math.nan)
    # A state whose arrays were forced non-finite behind the constructor's back: the step still refuses it.
    hacked = VehicleState._from_floats(
        0.0, [0.0, 0.0, -1.0, math.inf, 0.0, 0.0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0], [0.4] * 4
    )
    with pytest.raises(ValueError, match="velocity"):
        quad.step(hacked, quad.hover_commands(), H)
    with pytest.raises(ValueError, match="velocity"):
        quad.step_wrench(hacked, 40.0, np.zeros(3), H)
