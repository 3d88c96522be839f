"""Geometric PID (paper eq. (7), (8)): Lemma 1, the Lyapunov derivative along real trajectories,
the paper's dropped term, anti-windup, gain validation, interface and speed.

Equation numbers as the paper's LaTeX source numbers them (see
``companion/control/attitude/geometric_pid.py`` for the mapping to docs/ARCHITECTURE.md section 3's).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from companion.control.attitude import (
    AttitudeController,
    AttitudeReference,
    GeometricPID,
    make_attitude_controller,
    validate_attitude_gains,
)
from companion.control.attitude import lyapunov as lyap
from geopid.scenario import ScenarioError, load_scenario
from geopid.so3 import exp, hat

J_PAPER = np.diag([0.0820, 0.0845, 0.1377])  # paper section 5.2, kg m^2
GAINS = dict(K=(0.9, 1.0, 1.1), k_P=8.0, k_D=2.5, k_I=0.5)  # paper-helix (ARCHITECTURE.md section 8)


def make(variant: str = "corrected", **kw: object) -> GeometricPID:
    g = {**GAINS, **kw}
    return GeometricPID(J_PAPER, g["K"], g["k_P"], g["k_D"], g["k_I"], variant=variant)  # type: ignore[arg-type]


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return exp(v / np.linalg.norm(v) * rng.uniform(0.0, math.pi))


# --------------------------------------------------------------------------
# Smooth analytic desired attitude: R_d(t) = A exp(t a^) exp(phi(t) b^)
# with Omega_d = B^T a + phi' b and dOmega_d = -phi' b x (B^T a) + phi'' b.
# --------------------------------------------------------------------------


class SmoothReference:
    def __init__(self, A: np.ndarray, a: np.ndarray, b: np.ndarray, amp: float, freq: float) -> None:
        self.A, self.a, self.b, self.amp, self.freq = A, a, b, amp, freq

    def __call__(self, t: float) -> AttitudeReference:
        phi = self.amp * math.sin(self.freq * t)
        dphi = self.amp * self.freq * math.cos(self.freq * t)
        ddphi = -self.amp * self.freq**2 * math.sin(self.freq * t)
        B = exp(phi * self.b)
        R_d = self.A @ exp(t * self.a) @ B
        bta = B.T @ self.a
        omega_d = bta + dphi * self.b
        domega_d = -dphi * np.cross(self.b, bta) + ddphi * self.b
        return AttitudeReference(R_d, omega_d, domega_d)


def test_smooth_reference_is_consistent() -> None:
    """The test's reference: dR_d/dt = R_d Omega_d^ and d Omega_d/dt = dOmega_d (finite differences)."""
    ref = SmoothReference(
        exp(np.array([0.3, -0.2, 1.0])), np.array([0.4, -0.3, 0.8]), np.array([0.6, 0.0, 0.8]), 0.7, 2.0
    )
    t, h = 0.37, 1e-5
    r = ref(t)
    dR = (ref(t + h).R_d - ref(t - h).R_d) / (2 * h)
    dW = (ref(t + h).Omega_d - ref(t - h).Omega_d) / (2 * h)
    assert np.allclose(dR, r.R_d @ hat(r.Omega_d), atol=1e-8)
    assert np.allclose(dW, r.dOmega_d, atol=1e-8)


# --------------------------------------------------------------------------
# Lemma 1: d/dt <K, I - Q> = omega^T S_K(Q)
# --------------------------------------------------------------------------


def test_lemma1_derivative_by_finite_differences() -> None:
    """Along random R(t), R_d(t): 5-point central difference of <K, I - Q> vs omega^T S_K(Q), sign included."""
    rng = np.random.default_rng(1)
    K = GAINS["K"]
    worst = 0.0
    for _ in range(40):
        R0, Rd0 = random_rotation(rng), random_rotation(rng)
        a, b, c, d = (rng.normal(size=3) for _ in range(4))

        # R(t) = R0 exp(t a^) exp(t^2 b^): body rate Omega = exp(t^2 b^)^T a + 2 t b
        def R(t: float) -> np.ndarray:
            return R0 @ exp(t * a) @ exp(t * t * b)

        def Rd(t: float) -> np.ndarray:
            return Rd0 @ exp(t * c) @ exp(t * t * d)

        t = rng.uniform(-1.0, 1.0)
        Omega = exp(t * t * b).T @ a + 2 * t * b
        Omega_d = exp(t * t * d).T @ c + 2 * t * d
        Q, omega = lyap.error_state(R(t), Omega, Rd(t), Omega_d)
        h = 1e-3
        pot = [lyap.attitude_potential(Rd(t + k * h).T @ R(t + k * h), K) for k in (-2, -1, 1, 2)]
        numeric = (pot[0] - 8 * pot[1] + 8 * pot[2] - pot[3]) / (12 * h)
        analytic = float(omega @ lyap.s_k(Q, K))
        rel = abs(numeric - analytic) / max(abs(analytic), 1e-300)
        assert abs(analytic) > 1e-3  # a non-trivial case: the comparison has teeth
        assert rel < 1e-6, (numeric, analytic)
        worst = max(worst, rel)
    print(f"Lemma 1: worst relative error {worst:.2e}")


def test_s_k_of_rotation_about_principal_axis() -> None:
    """Q = exp(theta e_1^): S_K = (k2 + k3) sin(theta) e_1 (restoring towards I; vanishes at pi)."""
    k1, k2, k3 = GAINS["K"]
    for theta in (0.3, 2.0, math.pi - 1e-3):
        s = lyap.s_k(exp(np.array([theta, 0.0, 0.0])), GAINS["K"])
        assert np.allclose(s, [(k2 + k3) * math.sin(theta), 0.0, 0.0], atol=1e-14)


# --------------------------------------------------------------------------
# The law against an independent numpy transcription of (3), (4), (6), (7), (8)
# --------------------------------------------------------------------------


def law_numpy(R, Omega, ref, F, J, K, k_P, k_D, k_I, corrected):  # type: ignore[no-untyped-def]
    Q = ref.R_d.T @ R  # (3)
    omega = Omega - Q.T @ ref.Omega_d  # (4)
    S = sum(K[i] * np.cross(Q.T @ np.eye(3)[i], np.eye(3)[i]) for i in range(3))  # (6)
    dF = np.linalg.solve(J, -k_P * S - k_D * omega)  # (7)
    tau = (
        k_I * F
        - k_P * S
        - k_D * omega
        + J @ (Q.T @ ref.dOmega_d - hat(omega) @ Q.T @ ref.Omega_d)
        - np.cross(J @ Omega, Q.T @ ref.Omega_d)
    )  # (8)
    if corrected:
        tau = tau - np.cross(J @ Omega, omega)
    return tau, dF


@pytest.mark.parametrize("variant", ["paper", "corrected"])
def test_law_matches_numpy_transcription(variant: str) -> None:
    rng = np.random.default_rng(2)
    J = np.array([[0.082, 0.002, -0.001], [0.002, 0.0845, 0.003], [-0.001, 0.003, 0.1377]])
    c = GeometricPID(J, GAINS["K"], GAINS["k_P"], GAINS["k_D"], GAINS["k_I"], variant=variant)
    for _ in range(20):
        R = random_rotation(rng)
        Omega = rng.normal(size=3)
        ref = AttitudeReference(random_rotation(rng), rng.normal(size=3), rng.normal(size=3))
        F = rng.normal(size=3)
        tau, dF = c.evaluate(R, Omega, ref, F)
        tau_np, dF_np = law_numpy(
            R, Omega, ref, F, J, GAINS["K"], GAINS["k_P"], GAINS["k_D"], GAINS["k_I"], variant == "corrected"
        )
        assert np.allclose(tau, tau_np, rtol=1e-12, atol=1e-12)
        assert np.allclose(dF, dF_np, rtol=1e-12, atol=1e-12)


def test_corrected_is_paper_minus_gyroscopic_error_term() -> None:
    """tau_corrected - tau_paper = -(J Omega) x omega, and tau_corrected has -(J Omega) x Omega in full."""
    rng = np.random.default_rng(3)
    p, c = make("paper"), make("corrected")
    for _ in range(10):
        R, Omega, F = random_rotation(rng), rng.normal(size=3), rng.normal(size=3)
        ref = AttitudeReference(random_rotation(rng), rng.normal(size=3), rng.normal(size=3))
        tp, _ = p.evaluate(R, Omega, ref, F)
        tc, _ = c.evaluate(R, Omega, ref, F)
        Q, omega = lyap.error_state(R, Omega, ref.R_d, ref.Omega_d)
        S = lyap.s_k(Q, GAINS["K"])
        assert np.allclose(tc - tp, -np.cross(J_PAPER @ Omega, omega), atol=1e-12)
        full = (
            GAINS["k_I"] * F
            - GAINS["k_P"] * S
            - GAINS["k_D"] * omega
            + J_PAPER @ (Q.T @ ref.dOmega_d - np.cross(omega, Q.T @ ref.Omega_d))
            - np.cross(J_PAPER @ Omega, Omega)
        )
        assert np.allclose(tc, full, atol=1e-12)


# --------------------------------------------------------------------------
# dV/dt along closed-loop trajectories (continuous time, RK4)
# --------------------------------------------------------------------------


def closed_loop_rhs(ctrl: GeometricPID, ref_fn, dist_fn):  # type: ignore[no-untyped-def]
    """Vector field of (R, Omega, F_I): dR = R Omega^ (1), J dOmega = (J Omega) x Omega + tau + D (2)/(21), (7)."""
    J_inv = np.linalg.inv(J_PAPER)

    def f(t: float, y: np.ndarray) -> np.ndarray:
        R, Omega, F = y[:9].reshape(3, 3), y[9:12], y[12:15]
        tau, dF = ctrl.evaluate(R, Omega, ref_fn(t), F)
        D = dist_fn(t) if dist_fn is not None else 0.0
        dOmega = J_inv @ (np.cross(J_PAPER @ Omega, Omega) + tau + D)
        return np.concatenate(((R @ hat(Omega)).ravel(), dOmega, dF))

    return f


def rk4(f, t: float, y: np.ndarray, h: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    k1 = f(t, y)
    k2 = f(t + h / 2, y + h / 2 * k1)
    k3 = f(t + h / 2, y + h / 2 * k2)
    k4 = f(t + h, y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def V_of(y: np.ndarray, t: float, ref_fn) -> float:  # type: ignore[no-untyped-def]
    R, Omega, F = y[:9].reshape(3, 3), y[9:12], y[12:15]
    ref = ref_fn(t)
    Q, omega = lyap.error_state(R, Omega, ref.R_d, ref.Omega_d)
    return lyap.lyapunov_V(Q, omega, F, J_PAPER, GAINS["k_P"], GAINS["K"])


def numeric_vdot(f, t: float, y: np.ndarray, ref_fn, delta: float = 1e-4) -> float:  # type: ignore[no-untyped-def]
    """dV/dt at (t, y) along the flow of f: RK4 steps of +-delta, 5-point stencil (error O(delta^4))."""
    samples = {}
    for direction in (1, -1):
        yy, tt = y, t
        for j in (1, 2):
            yy = rk4(f, tt, yy, direction * delta)
            tt = t + direction * j * delta
            samples[direction * j] = V_of(yy, tt, ref_fn)
    return (samples[-2] - 8 * samples[-1] + 8 * samples[1] - samples[2]) / (12 * delta)


def dV_residuals(variant: str, disturbance: bool = False) -> list[tuple[float, float, float, float, float]]:
    """At 16 checkpoints of a 0.8 s closed-loop trajectory from a large error, tracking a moving R_d:
    (numeric dV/dt, paper's (20), dropped term, disturbance term, scale).

    The trajectory is integrated by RK4 with h = 1e-3; at each checkpoint the
    flow is continued with RK4 steps of delta = 1e-4 forward and backward and
    V is differentiated with the 5-point stencil (truncation O(delta^4)).
    """
    ref_fn = SmoothReference(
        exp(np.array([0.2, 0.1, -0.4])), np.array([1.5, -2.5, 4.0]), np.array([0.0, 0.6, 0.8]), 0.8, 2.5
    )
    dist_fn = None
    if disturbance:

        def dist_fn(t: float) -> np.ndarray:
            return np.array([0.10, -0.06, 0.04]) + np.array([0.05, 0.05, 0.02]) * np.sin(
                math.pi * t + np.array([0.0, math.pi / 2, math.pi / 4])
            )

    ctrl = make(variant)
    f = closed_loop_rhs(ctrl, ref_fn, dist_fn)
    R0 = ref_fn(0.0).R_d @ exp(np.array([1.2, -1.0, 0.9]))  # about 100 deg away
    y = np.concatenate((R0.ravel(), np.array([1.5, -2.0, 1.0]), np.zeros(3)))  # F_I(0) = 0 (7)
    t, h = 0.0, 1e-3
    out = []
    for k in range(1, 801):
        y = rk4(f, t, y, h)
        t = k * h
        if k % 50 == 0:
            numeric = numeric_vdot(f, t, y, ref_fn)
            R, Omega, F = y[:9].reshape(3, 3), y[9:12], y[12:15]
            ref = ref_fn(t)
            _, omega = lyap.error_state(R, Omega, ref.R_d, ref.Omega_d)
            paper = lyap.vdot_paper(omega, F, GAINS["k_D"], GAINS["k_I"])
            dropped = lyap.dropped_term(Omega, omega, F, J_PAPER)
            dterm = lyap.disturbance_term(omega, F, dist_fn(t)) if dist_fn else 0.0
            scale = abs(paper) + abs(dropped) + abs(dterm)
            out.append((numeric, paper, dropped, dterm, scale))
    return out


def test_dV_dt_corrected_matches_paper_formula() -> None:
    """Corrected law: numeric dV/dt == -k_DI|omega|^2 - k_I|F_I - omega|^2 (paper (20)) to < 1e-6 relative,
    although the dropped term is not small along this trajectory (it is cancelled by the correction)."""
    res = dV_residuals("corrected")
    worst = max(abs(n - p) / s for n, p, d, _, s in res)
    assert worst < 1e-6
    assert all(n < 0.0 for n, *_ in res)  # V decreases
    assert max(abs(d) / abs(p) for n, p, d, _, s in res) > 0.04  # the term exists here, and is cancelled
    print(f"corrected: max |num - (20)| / scale = {worst:.2e}")


def test_dV_dt_paper_variant_differs_by_exactly_the_dropped_term() -> None:
    """Paper law (8): numeric dV/dt == (20) + (-F_I^T((J Omega) x omega)) to < 1e-6 relative,
    and the paper's (20) alone is off by far more than that."""
    res = dV_residuals("paper")
    worst = max(abs(n - p - d) / s for n, p, d, _, s in res)
    assert worst < 1e-6
    paper_claim_error = max(abs(n - p) / s for n, p, d, _, s in res)
    assert paper_claim_error > 1e-2
    print(
        f"paper: max |num - (20) - dropped| / scale = {worst:.2e}; max |num - (20)| / scale = {paper_claim_error:.2e}"
    )


def test_dV_dt_with_disturbance_has_theorem2_term() -> None:
    """Theorem 2 (21), (23): with D, the corrected law's dV/dt gains exactly (2 omega - F_I)^T D (sign checked)."""
    res = dV_residuals("corrected", disturbance=True)
    worst = max(abs(n - p - dt) / s for n, p, d, dt, s in res)
    assert worst < 1e-6
    assert max(abs(dt) / s for n, p, d, dt, s in res) > 1e-3  # the term is resolved by the test
    flipped = max(abs(n - p + dt) / s for n, p, d, dt, s in res)
    assert flipped > 1e-3  # the opposite sign would be detected


def test_paper_law_can_increase_V() -> None:
    """Not only a gap in the proof: under the law (8) as printed V increases at some states.

    dV/dt = -k_DI|omega|^2 - k_I|d|^2 - d^T c with d = F_I - omega, c = (J Omega) x omega
    (omega^T c = 0) is maximal over F_I at d = -c / (2 k_I), where it is
    -k_DI|omega|^2 + |c|^2 / (4 k_I) > 0 once |(J Omega) x omega| > 2 sqrt(k_I k_DI) |omega|,
    e.g. tracking a fast yaw spin (Omega_d = 20 rad/s about z, |J Omega| = 2.75 N m s > 2).
    The corrected law decreases V at the same state.
    """
    ref_fn = SmoothReference(np.eye(3), np.array([0.0, 0.0, 20.0]), np.array([1.0, 0.0, 0.0]), 0.0, 1.0)
    omega = np.array([0.3, 0.0, 0.0])
    Omega = omega + np.array([0.0, 0.0, 20.0])  # Q = I at t = 0
    c = np.cross(J_PAPER @ Omega, omega)
    F = omega - c / (2 * GAINS["k_I"])
    y = np.concatenate((np.eye(3).ravel(), Omega, F))
    results = {}
    for variant in ("paper", "corrected"):
        f = closed_loop_rhs(make(variant), ref_fn, None)
        results[variant] = numeric_vdot(f, 0.0, y, ref_fn)
        closed = lyap.vdot_true(variant, Omega, omega, F, J_PAPER, GAINS["k_D"], GAINS["k_I"])
        assert results[variant] == pytest.approx(closed, rel=1e-6)
    assert results["paper"] > 0.1  # V grows under the published law (0.16 W here)
    assert results["corrected"] < 0.0
    bound = -(GAINS["k_D"] - GAINS["k_I"]) * omega @ omega + c @ c / (4 * GAINS["k_I"])
    assert results["paper"] == pytest.approx(bound, rel=1e-6)


def test_vdot_true_combines_terms() -> None:
    rng = np.random.default_rng(4)
    Omega, omega, F, D = (rng.normal(size=3) for _ in range(4))
    p = lyap.vdot_paper(omega, F, 2.5, 0.5)
    assert p == pytest.approx(-2.0 * omega @ omega - 0.5 * (F - omega) @ (F - omega))
    assert lyap.vdot_true("corrected", Omega, omega, F, J_PAPER, 2.5, 0.5) == pytest.approx(p)
    assert lyap.vdot_true("paper", Omega, omega, F, J_PAPER, 2.5, 0.5, D=D) == pytest.approx(
        p - F @ np.cross(J_PAPER @ Omega, omega) + (2 * omega - F) @ D
    )
    with pytest.raises(ValueError, match="variant"):
        lyap.vdot_true("pd", Omega, omega, F, J_PAPER, 2.5, 0.5)


def test_theorem2_set_is_the_wrong_way_round() -> None:
    """The paper's set N (22) excludes small nonzero errors and contains huge ones: it is where
    dV/dt <= 0 is guaranteed, not where the errors converge to."""
    gamma = 0.2
    small = lyap.theorem2_region(np.array([1e-3, 0, 0]), np.zeros(3), 2.5, 0.5, gamma)
    huge = lyap.theorem2_region(np.array([50.0, 0, 0]), np.zeros(3), 2.5, 0.5, gamma)
    assert not small["in_paper_set_N"] and small["in_bounded_set_B"]
    assert huge["in_paper_set_N"] and not huge["in_bounded_set_B"]


# --------------------------------------------------------------------------
# Discrete integrator, PD, anti-windup
# --------------------------------------------------------------------------


def test_explicit_euler_integration_and_first_step_uses_zero() -> None:
    c = make()
    R = exp(np.array([0.4, -0.3, 0.2]))
    Omega = np.array([0.1, -0.2, 0.3])
    ref = AttitudeReference.constant(np.eye(3))
    tau0 = c.update(R, Omega, ref, 0.004)
    assert np.all(c.last.integrator == 0.0) and np.all(c.last.terms["I"] == 0.0)  # F_I(0) = 0 (7)
    _, dF = c.evaluate(R, Omega, ref, np.zeros(3))
    assert np.allclose(c.F_I, 0.004 * dF, rtol=1e-14, atol=0)
    tau1 = c.update(R, Omega, ref, 0.004)
    assert np.allclose(tau1 - tau0, GAINS["k_I"] * 0.004 * dF, atol=1e-12)
    assert np.allclose(sum(c.last.terms.values()), tau1, atol=1e-12)
    c.reset()
    assert np.all(c.F_I == 0.0) and c.last is None


def test_pd_is_pid_without_integral() -> None:
    rng = np.random.default_rng(5)
    pd, pid = make(k_I=0.0), make()
    assert pd.name == "geometric_pd"
    ref = AttitudeReference(random_rotation(rng), rng.normal(size=3), rng.normal(size=3))
    R, Omega = random_rotation(rng), rng.normal(size=3)
    for _ in range(5):
        t_pd = pd.update(R, Omega, ref, 0.01)
    assert np.all(pd.F_I == 0.0)
    assert np.allclose(t_pd, pid.evaluate(R, Omega, ref, np.zeros(3))[0], atol=1e-13)


def test_anti_windup_saturated_holds_integrator() -> None:
    """Held state (30 deg error, at rest): saturated=True keeps F_I frozen; without it F_I grows without bound."""
    R = exp(np.array([0.5, 0.2, -0.1]))
    Omega = np.zeros(3)
    ref = AttitudeReference.constant(np.eye(3))
    wind, hold = make(), make()
    for _ in range(2500):  # 10 s at 250 Hz
        wind.update(R, Omega, ref, 0.004, saturated=False)
        hold.update(R, Omega, ref, 0.004, saturated=True)
    assert np.linalg.norm(wind.F_I) > 50.0  # grows linearly: ~ |J^-1 k_P S_K| t
    assert np.linalg.norm(hold.F_I) == 0.0  # every component would grow |tau|: held
    assert hold.last.integrating == (False, False, False)


def test_anti_windup_conditional_allows_unwinding_only() -> None:
    """Wound-up F_I, then saturated: components move only where they reduce |tau_i| (dF_i tau_i <= 0)."""
    rng = np.random.default_rng(6)
    c = make()
    ref = AttitudeReference.constant(np.eye(3))
    for _ in range(200):
        R, Omega = random_rotation(rng), rng.normal(size=3)
        c.F_I = rng.normal(scale=5.0, size=3)
        f0 = c.F_I
        tau = c.update(R, Omega, ref, 0.004, saturated=True)
        step = c.F_I - f0
        assert np.all(step * tau <= 0.0)
    # "freeze" holds everything
    fz = GeometricPID(J_PAPER, **GAINS, anti_windup="freeze")
    fz.F_I = np.array([1.0, -2.0, 3.0])
    fz.update(exp(np.array([0.3, 0.0, 0.0])), np.zeros(3), ref, 0.01, saturated=True)
    assert np.array_equal(fz.F_I, [1.0, -2.0, 3.0])


def test_anti_windup_with_torque_limit_in_closed_loop() -> None:
    """Rigid body, torque clipped to 0.5 N m per axis (flag raised when clipped), 150 deg step:
    with anti-windup F_I stays small and the overshoot is smaller than without."""
    from sim_bridge.plant.rotation import PaperExplicit

    plant = PaperExplicit(J_PAPER)
    ref = AttitudeReference.constant(np.eye(3))
    results = {}
    for mode in ("conditional", "none"):
        c = GeometricPID(J_PAPER, **GAINS, anti_windup=mode)
        R, W = exp(np.array([0.0, math.radians(150.0), 0.0])), np.zeros(3)
        sat, max_f, angles = False, 0.0, []
        for _ in range(2500):
            tau = c.update(R, W, ref, 0.004, saturated=sat)
            clipped = np.clip(tau, -0.5, 0.5)
            sat = bool(np.any(clipped != tau))
            R, W = plant.step(R, W, clipped, 0.004)
            max_f = max(max_f, float(np.linalg.norm(c.F_I)))
            angles.append(lyap.error_state(R, W, np.eye(3), np.zeros(3))[0])
        ang = np.array([math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(q) - 1) / 2)))) for q in angles])
        first_zero = int(np.argmax(ang < 5.0))
        results[mode] = (max_f, float(np.max(ang[first_zero:])), float(ang[-1]))
    (f_aw, over_aw, end_aw), (f_no, over_no, _) = results["conditional"], results["none"]
    assert f_aw < 0.5 * f_no
    assert over_aw < over_no
    assert end_aw < 0.5
    print(f"anti-windup: max|F_I| {f_aw:.2f} vs {f_no:.2f} rad/s; overshoot {over_aw:.1f} vs {over_no:.1f} deg")


# --------------------------------------------------------------------------
# Gains, inputs, interface
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, pattern",
    [
        (dict(k_D=0.5, k_I=0.5), r"k_D = 0.5 must exceed k_I = 0.5.*Theorem 1"),
        (dict(k_D=0.4, k_I=0.5), r"Theorem 1"),
        (dict(K=(1.0, 1.0, 1.1)), r"distinct.*Lemma 1"),
        (dict(K=(0.9, -1.0, 1.1)), r"K\[1\].*Lemma 1"),
        (dict(K=(0.9, 0.0, 1.1)), r"K\[1\].*Lemma 1"),
        (dict(K=(0.9, 1.0)), r"K.*Lemma 1"),
        (dict(k_P=0.0), r"k_P.*Theorem 1"),
        (dict(k_I=-0.1), r"k_I.*Theorem 1"),
        (dict(k_P=float("nan")), r"k_P"),
    ],
)
def test_gain_validation_messages(kw: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        make(**kw)
    g = {**GAINS, **kw}
    with pytest.raises(ScenarioError, match=pattern):
        validate_attitude_gains(g["K"], g["k_P"], g["k_D"], g["k_I"])


def test_gains_accept_numpy_and_pd() -> None:
    assert validate_attitude_gains(np.array([0.9, 1.0, 1.1]), np.float64(8), 2.5, 0) == ((0.9, 1.0, 1.1), 8.0, 2.5, 0.0)


def test_bad_inputs_raise_clear_errors() -> None:
    c = make()
    ref = AttitudeReference.constant(np.eye(3))
    with pytest.raises(ValueError, match=r"R: expected shape \(3, 3\)"):
        c.update(np.eye(4), np.zeros(3), ref, 0.01)
    with pytest.raises(ValueError, match=r"Omega: expected shape \(3,\)"):
        c.update(np.eye(3), np.zeros(2), ref, 0.01)
    with pytest.raises(ValueError, match=r"Omega: expected shape \(3,\)"):
        c.update(np.eye(3), np.zeros((3, 1)), ref, 0.01)
    with pytest.raises(ValueError, match=r"ref.Omega_d: expected shape \(3,\)"):
        c.update(np.eye(3), np.zeros(3), AttitudeReference(np.eye(3), np.zeros((1, 3)), np.zeros(3)), 0.01)
    with pytest.raises(ValueError, match="dt"):
        c.update(np.eye(3), np.zeros(3), ref, 0.0)
    with pytest.raises(ValueError, match="dt"):
        c.update(np.eye(3), np.zeros(3), ref, float("nan"))
    with pytest.raises(ValueError, match="ref"):
        c.update(np.eye(3), np.zeros(3), object(), 0.01)
    with pytest.raises(ValueError, match="non-finite"):
        c.update(np.eye(3), np.array([np.nan, 0.0, 0.0]), ref, 0.01)
    with pytest.raises(ValueError, match="variant"):
        make("published")
    with pytest.raises(ValueError, match="inertia"):
        GeometricPID(np.diag([1.0, -1.0, 1.0]), **GAINS)
    # lists are accepted on the slow path
    tau = c.update(np.eye(3).tolist(), [0.0, 0.0, 0.0], ref, 0.01)
    assert tau.shape == (3,) and np.all(tau == 0.0)


def test_interface_and_factory_from_scenario() -> None:
    from mixer.airframe import default_airframe

    sc = load_scenario("paper-helix")
    af = default_airframe()
    c = make_attitude_controller(sc.control, af)
    assert isinstance(c, GeometricPID) and isinstance(c, AttitudeController)
    assert c.variant == "corrected" and c.K == (0.9, 1.0, 1.1) and (c.k_P, c.k_D, c.k_I) == (8.0, 2.5, 0.5)
    assert np.allclose(c.J, af.inertia)
    sc_p = load_scenario("paper-helix", overrides=['control.variant="paper"'])
    assert make_attitude_controller(sc_p.control, af).variant == "paper"
    pd = make_attitude_controller(sc.control, af, name="geometric_pd")
    assert pd.k_I == 0.0 and pd.name == "geometric_pd"
    with pytest.raises(ValueError, match="not a registered attitude law"):
        make_attitude_controller(sc.control, af, name="lqr")
    d = c.last
    assert d is None
    c.update(exp(np.array([0.1, 0.2, 0.3])), np.zeros(3), AttitudeReference.constant(np.eye(3)), 0.004)
    d = c.last
    assert d.controller == "geometric_pid" and d.Q.shape == (3, 3) and d.S_K.shape == (3,)
    assert d.angle_error == pytest.approx(np.linalg.norm([0.1, 0.2, 0.3]), rel=1e-12)
    assert set(d.terms) == {"P", "D", "I", "feedforward", "correction"}


def test_update_is_fast() -> None:
    """One update in ~10-20 us is the budget (250 Hz loop, benchmarked); measured ~4 us."""
    c = make()
    R = exp(np.array([0.3, -0.2, 0.5]))
    W = np.array([0.1, 0.2, -0.3])
    ref = AttitudeReference(exp(np.array([0.1, 0.1, 0.1])), np.array([0.2, 0.1, 0.3]), np.array([0.01, 0.02, 0.03]))
    n, best = 2000, float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            c.update(R, W, ref, 0.004)
        best = min(best, (time.perf_counter() - t0) / n)
    print(f"GeometricPID.update: {best * 1e6:.2f} us")
    assert best < 20e-6
