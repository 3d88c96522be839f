r"""Lemma 1 and the Lyapunov function of Theorem 1 along closed-loop runs.

Uses the attitude package's own pieces: the law
:meth:`companion.control.attitude.GeometricPID.evaluate` (paper (7)-(8), no
state change) and :mod:`companion.control.attitude.lyapunov` (``V`` (9)-(10),
the claimed ``dV/dt`` (19)-(20), the dropped term ``-F_I^T((J Omega) x omega)``,
Theorem 2's ``(2 omega - F_I)^T D`` (23), ``vdot_true``).

Two kinds of run:

* :func:`continuous_run`: the attitude loop alone in continuous time --
  ``dR/dt = R Omega^`` (1), ``J dOmega/dt = (J Omega) x Omega + tau + D`` (2)/(21),
  ``J dF_I/dt`` (7) -- integrated by RK4 (step ``h``, 15 numbers) on a fast
  tumbling ``R_d(t)`` (``TumblingAttitude``, analytic ``Omega_d``, ``dOmega_d``),
  from a large initial error. ``V`` is sampled every step and differentiated
  with the 5-point stencil (truncation ``O(h^4)``), so the residuals against
  the formulas measure the formulas, not the numerics.
* :func:`flight_vdot`: the recorded paper-helix flight (``h = 0.01`` s, the
  paper's discrete scheme, zero-order-hold torque, explicit-Euler ``F_I``):
  ``V_k`` from the records, central difference. There the residual is the
  discretisation's (``O(h)``), which the report says.

:func:`lemma1_check`: along the continuous run, ``d/dt <K, I - Q>`` by the same
stencil against ``omega^T S_K(Q)`` (Lemma 1), relative error, and the same with
the sign flipped (so a sign error would show).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.control.attitude import GeometricPID
from companion.control.attitude import lyapunov as lyap
from companion.control.attitude_reference import TumblingAttitude
from geopid.so3 import angle, exp, hat

Array = NDArray[np.float64]


def paper_disturbance() -> Callable[[float], Array]:
    """paper-helix's disturbance torque ``D(t)`` (N m, body; ARCHITECTURE.md section 8), the plant's own object."""
    from geopid.lab.offline import make_disturbance
    from geopid.scenario import load_scenario

    d = make_disturbance(load_scenario("paper-helix"))
    assert d is not None
    return lambda t: np.asarray(d(t), dtype=float)


@dataclass
class LyapunovRun:
    """Samples along one run (one row per sample; interior samples only where a derivative is needed).

    Attributes:
        t: (M,) s. V: (M,) J. vdot_num: (M,) W, numerical derivative of V (NaN at the ends).
        vdot_paper: (M,) W, (19)-(20) (+ (23)'s disturbance term when ``D`` acts).
        vdot_corrected: (M,) W, ``vdot_true`` of the variant (paper: + the dropped term).
        dropped: (M,) W, ``-F_I^T((J Omega) x omega)``.
        att_deg: (M,) angle of ``Q``. potential: (M,) ``<K, I - Q>``. lemma_rhs: (M,) ``omega^T S_K(Q)``.
        potential_dot_num: (M,) numerical derivative of ``<K, I - Q>`` (1/s).
    """

    variant: str
    disturbed: bool
    t: Array
    V: Array
    vdot_num: Array
    vdot_paper: Array
    vdot_corrected: Array
    dropped: Array
    att_deg: Array
    potential: Array
    lemma_rhs: Array
    potential_dot_num: Array


def _stencil(y: Array, h: float) -> Array:
    """5-point derivative of uniformly sampled ``y`` (NaN for the two samples at each end)."""
    d = np.full_like(y, np.nan)
    d[2:-2] = (y[:-4] - 8.0 * y[1:-3] + 8.0 * y[3:-1] - y[4:]) / (12.0 * h)
    return d


def continuous_run(
    variant: str,
    gains: Any,
    J: Array,
    T: float = 4.0,
    h: float = 2e-3,
    reference: TumblingAttitude | None = None,
    disturbance: Callable[[float], Array] | None = None,
    initial_error: Sequence[float] = (1.2, -1.0, 1.1),
    initial_rate_error: Sequence[float] = (1.5, -2.0, 1.0),
) -> LyapunovRun:
    """RK4 run of the continuous closed loop (module docstring) and ``V`` along it.

    Args:
        gains: ``K``, ``k_P``, ``k_D``, ``k_I`` (``scenario`` ``AttitudeGains``).
        disturbance: ``t -> D (3,)`` N m acting on the body (Theorem 2), or ``None``.
        reference: default a tumble at 8 rad/s about ~z with a 0.5 rad nod at 1.5 rad/s.
        initial_error: rotation vector (rad) of ``Q(0)`` (default about 110 deg).
        initial_rate_error: ``omega(0)`` (rad/s) on top of ``Omega_d(0)``.
    """
    ref = reference or TumblingAttitude((0.3, 0.2, 1.0), 8.0, (1.0, 0.0, 0.0), 0.5, 1.5)
    ctrl = GeometricPID(J, gains.K, gains.k_P, gains.k_D, gains.k_I, variant=variant)
    J_inv = np.linalg.inv(J)

    def rhs(t: float, y: Array) -> Array:
        R, Om, F = y[:9].reshape(3, 3), y[9:12], y[12:15]
        tau, dF = ctrl.evaluate(R, Om, ref.sample(t), F)
        D = disturbance(t) if disturbance is not None else 0.0
        dOm = J_inv @ (np.cross(J @ Om, Om) + tau + D)  # (2) / (21)
        return np.concatenate(((R @ hat(Om)).ravel(), dOm, dF))

    r0 = ref.sample(0.0)
    R0 = r0.R_d @ exp(np.asarray(initial_error, dtype=float))
    Om0 = R0.T @ r0.R_d @ r0.Omega_d + np.asarray(initial_rate_error, dtype=float)
    y = np.concatenate((R0.ravel(), Om0, np.zeros(3)))  # F_I(0) = 0 (7)
    n = int(round(T / h))
    rows = []
    for k in range(n + 1):
        t = k * h
        R, Om, F = y[:9].reshape(3, 3), y[9:12], y[12:15]
        s = ref.sample(t)
        Q, w = lyap.error_state(R, Om, s.R_d, s.Omega_d)
        D = disturbance(t) if disturbance is not None else None
        vp = lyap.vdot_paper(w, F, gains.k_D, gains.k_I) + (lyap.disturbance_term(w, F, D) if D is not None else 0.0)
        vc = lyap.vdot_true(variant, Om, w, F, J, gains.k_D, gains.k_I, D=D)
        rows.append(
            (
                t,
                lyap.lyapunov_V(Q, w, F, J, gains.k_P, gains.K),
                vp,
                vc,
                lyap.dropped_term(Om, w, F, J),
                math.degrees(angle(Q)),
                lyap.attitude_potential(Q, gains.K),
                float(w @ lyap.s_k(Q, gains.K)),
            )
        )
        if k == n:
            break
        k1 = rhs(t, y)
        k2 = rhs(t + h / 2, y + h / 2 * k1)
        k3 = rhs(t + h / 2, y + h / 2 * k2)
        k4 = rhs(t + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    a = np.array(rows)
    return LyapunovRun(
        variant,
        disturbance is not None,
        a[:, 0],
        a[:, 1],
        _stencil(a[:, 1], h),
        a[:, 2],
        a[:, 3],
        a[:, 4],
        a[:, 5],
        a[:, 6],
        a[:, 7],
        _stencil(a[:, 6], h),
    )


def residuals(run: LyapunovRun) -> dict[str, float]:
    """Max residuals of the numerical ``dV/dt`` against the paper's and the corrected formula (W and relative).

    ``scale`` is ``max |dV/dt|`` (numerical); ``rel_*`` are the residuals over it.
    ``vdot_max`` is the largest numerical ``dV/dt`` (positive: ``V`` grew); ``V_rise_max``
    the largest rise of ``V`` above its running minimum (J).
    """
    ok = np.isfinite(run.vdot_num)
    num = run.vdot_num[ok]
    rp = float(np.max(np.abs(num - run.vdot_paper[ok])))
    rc = float(np.max(np.abs(num - run.vdot_corrected[ok])))
    scale = float(np.max(np.abs(num)))
    return {
        "max_resid_paper_formula": rp,
        "max_resid_corrected_formula": rc,
        "rel_resid_paper_formula": rp / scale,
        "rel_resid_corrected_formula": rc / scale,
        "scale": scale,
        "max_dropped_term": float(np.max(np.abs(run.dropped[ok]))),
        "vdot_max": float(np.max(num)),
        "V_rise_max": float(np.max(run.V - np.minimum.accumulate(run.V))),
        "V0": float(run.V[0]),
        "V_end": float(run.V[-1]),
        "att_end_deg": float(run.att_deg[-1]),
    }


def lemma1_check(run: LyapunovRun) -> dict[str, float]:
    """Lemma 1 along ``run``: ``max |d<K,I-Q>/dt - omega^T S_K| / max |omega^T S_K|``, and with the sign flipped."""
    ok = np.isfinite(run.potential_dot_num)
    num, rhs = run.potential_dot_num[ok], run.lemma_rhs[ok]
    scale = float(np.max(np.abs(rhs)))
    return {
        "rel_err": float(np.max(np.abs(num - rhs))) / scale,
        "rel_err_sign_flipped": float(np.max(np.abs(num + rhs))) / scale,
        "scale": scale,
    }


def flight_vdot(
    result: Any,
    gains: Any,
    J: Array,
    variant: str,
    disturbance: Callable[[float], Array] | None,
    t_max: float | None = None,
) -> dict[str, Any]:
    """``V`` along a recorded offline flight (``geopid.lab.offline.FlightResult``, control at every physics step).

    ``F_I`` at step ``k`` is the one the torque of step ``k`` used: the record
    holds the state after each tick, so it is the previous row (0 at the start, (7)).
    ``dV/dt`` by central differences over the physics step. Returns residuals
    like :func:`residuals` plus the time series (``t``, ``V``, ``vdot_num``,
    ``vdot_paper``, ``vdot_corrected``).
    """
    n = result.n if t_max is None else int(np.searchsorted(result.t, t_max))
    F = np.vstack((np.zeros((1, 3)), result.F_I[: n - 1]))
    F = np.where(np.isfinite(F), F, 0.0)
    V = np.empty(n)
    vp = np.empty(n)
    vc = np.empty(n)
    dropped = np.empty(n)
    for k in range(n):
        Q = result.R_d[k].T @ result.R[k]
        w = result.omega_err_vec[k]
        D = disturbance(result.t[k]) if disturbance is not None else None
        V[k] = lyap.lyapunov_V(Q, w, F[k], J, gains.k_P, gains.K)
        vp[k] = lyap.vdot_paper(w, F[k], gains.k_D, gains.k_I) + (
            lyap.disturbance_term(w, F[k], D) if D is not None else 0.0
        )
        vc[k] = lyap.vdot_true(variant, result.omega[k], w, F[k], J, gains.k_D, gains.k_I, D=D)
        dropped[k] = lyap.dropped_term(result.omega[k], w, F[k], J)
    h = result.physics_dt
    num = np.full(n, np.nan)
    num[1:-1] = (V[2:] - V[:-2]) / (2 * h)
    num[:3] = np.nan  # start-up ticks: Omega_d, dOmega_d of the finite difference are not yet defined (zero)
    ok = np.isfinite(num)
    scale = float(np.max(np.abs(num[ok])))
    rp = float(np.max(np.abs(num[ok] - vp[ok])))
    rc = float(np.max(np.abs(num[ok] - vc[ok])))
    return {
        "max_dropped_term": float(np.max(np.abs(dropped[ok]))),
        "max_resid_paper_formula": rp,
        "max_resid_corrected_formula": rc,
        "rel_resid_paper_formula": rp / scale,
        "rel_resid_corrected_formula": rc / scale,
        "scale": scale,
        "t_max": float(result.t[n - 1]),
        "series": {"t": result.t[:n], "V": V, "vdot_num": num, "vdot_paper": vp, "vdot_corrected": vc},
    }
