r"""The paper's Lyapunov function and its time derivative: as published, as corrected, and the gap.

Paper (Eslamiat, Wang, Sanyal), Theorem 1 proof and Theorem 2; equation numbers
as the paper's LaTeX source numbers them (see ``geometric_pid`` for the mapping
to docs/ARCHITECTURE.md section 3's numbers). Notation and
frames as :mod:`companion.control.attitude.geometric_pid`: ``Q = R_d^T R`` (3),
``omega = Omega - Q^T Omega_d`` (4) (rad/s, body), ``F_I`` (rad/s, body),
``J`` (kg m^2), torques (N m). ``V`` is in J (N m).

* :func:`lyapunov_V`, eq. (9)-(10)::

      V = 1/2 (F_I - omega)^T J (F_I - omega) + 1/2 omega^T J omega + k_P <K, I - Q>,
      <X, Y> = tr(X^T Y).

* :func:`vdot_paper`, eq. (19)-(20), the paper's claim::

      dV/dt = -k_DI |omega|^2 - k_I |F_I - omega|^2,   k_DI = k_D - k_I.

* :func:`dropped_term`: ``-F_I^T ((J Omega) x omega)``, the term the proof drops
  for the law (8) as printed (derivation in ``geometric_pid``'s docstring).
  So for ``variant="paper"`` the true derivative is
  ``vdot_paper + dropped_term``; for ``variant="corrected"`` it is ``vdot_paper``
  (:func:`vdot_true`). Both are checked against numerical derivatives along
  closed-loop trajectories in ``tests/companion/test_geometric_pid.py``.

* :func:`disturbance_term`, Theorem 2 (eq. (21), (23)): a torque ``D`` in
  ``J dOmega/dt = (J Omega) x Omega + tau + D`` adds ``(2 omega - F_I)^T D``.
  Checked: ``J domega`` gains ``+D`` and its coefficient in dV/dt is
  ``-(F_I - omega) + omega = 2 omega - F_I``, so the paper's term and sign are
  right (for the corrected law; the paper law also keeps the dropped term).

How much the dropped term matters: with ``d = F_I - omega`` and
``c = (J Omega) x omega`` (``omega^T c = 0``), the published law has
``dV/dt = -k_DI|omega|^2 - k_I|d|^2 - d^T c <= -(k_DI - |J Omega|^2 / (4 k_I)) |omega|^2``,
sharp (``d = -c / (2 k_I)``, ``omega`` orthogonal to ``J Omega``). So ``V`` is
non-increasing only while ``|J Omega| <= 2 sqrt(k_I k_DI)``: 2 N m s with the
paper-helix gains, i.e. body rates below about 14.5 rad/s about z (24 rad/s
about x) on the paper's quadrotor. Above that ``V`` can grow (a test builds such
a state while tracking a 20 rad/s yaw spin). The corrected law has no such limit.

What Theorem 2 gets wrong (:func:`theorem2_region`): from
``dV/dt <= -k_DI|omega|^2 - k_I|F_I - omega|^2 + gamma |2 omega - F_I|`` (its (25)-(26))
the paper concludes convergence to the set (22)
``N = {gamma |2 omega - F_I| <= k_DI |omega|^2 + k_I |F_I - omega|^2}``. That is the
set where ``dV/dt <= 0`` is *guaranteed*; it contains every large ``(omega, F_I)``
and, near the origin, only the origin (the left side is linear, the right
quadratic). The trajectories are not driven into it. The correct reading is
the complement ``B = {gamma |2 omega - F_I| > k_DI |omega|^2 + k_I |F_I - omega|^2}``,
a bounded set around ``(omega, F_I) = 0`` (of size ``~ gamma / min(k_DI, k_I)``)
outside which ``V`` decreases, so the errors are ultimately bounded by the
smallest sublevel set of ``V`` containing ``B x SO(3)`` -- and since ``B`` says
nothing about ``Q``, a bound on ``Q`` needs that sublevel set (the paper gives
none). ``N`` is also written as a set of ``(Q, omega)`` but depends on ``F_I``.

Theorem 1 has a further gap: from ``omega -> 0`` and ``F_I - omega -> 0`` the
proof concludes ``Q -> I``; the invariance argument only gives ``S_K(Q) -> 0``,
i.e. ``Q`` tends to one of the four critical points of ``<K, I - Q>`` (``I`` and
the rotations by pi about ``e_1, e_2, e_3``), ``I`` for almost every initial
condition (hence "almost global").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def _mat(x: ArrayLike, name: str) -> Array:
    m = np.asarray(x, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: expected a finite (3, 3) matrix, got shape {m.shape}")
    return m


def _vec(x: ArrayLike, name: str) -> Array:
    v = np.asarray(x, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected a finite (3,) vector, got {v!r}")
    return v


def _inertia(J: ArrayLike) -> Array:
    j = np.asarray(J, dtype=float)
    if j.shape == (3,):
        j = np.diag(j)
    return _mat(j, "J (kg m^2)")


def error_state(R: ArrayLike, Omega: ArrayLike, R_d: ArrayLike, Omega_d: ArrayLike) -> tuple[Array, Array]:
    """``(Q, omega)``: ``Q = R_d^T R`` (3) (3, 3) and ``omega = Omega - Q^T Omega_d`` (4) (3,) rad/s."""
    q = _mat(R_d, "R_d").T @ _mat(R, "R")
    return q, _vec(Omega, "Omega") - q.T @ _vec(Omega_d, "Omega_d")


def attitude_potential(Q: ArrayLike, K: Sequence[float] | ArrayLike) -> float:
    """``<K, I - Q> = tr(K (I - Q))`` for ``K = diag(k)`` (Lemma 1), dimensionless."""
    q = _mat(Q, "Q")
    k = _vec(K, "K")
    return float(np.sum(k * (1.0 - np.diag(q))))


def s_k(Q: ArrayLike, K: Sequence[float] | ArrayLike) -> Array:
    """``S_K(Q) = sum_i k_i (Q^T e_i) x e_i`` (6), (3,); reference implementation with numpy."""
    q = _mat(Q, "Q")
    k = _vec(K, "K")
    e = np.eye(3)
    total = np.zeros(3)  # as sum() from 0: the same additions in the same order
    for i in range(3):
        total = total + k[i] * np.cross(q.T @ e[i], e[i])
    return total


def lyapunov_V(
    Q: ArrayLike, omega: ArrayLike, F_I: ArrayLike, J: ArrayLike, k_P: float, K: Sequence[float] | ArrayLike
) -> float:
    """``V`` of (9)-(10) (J = N m) for ``Q`` (3, 3), ``omega`` (3,) rad/s, ``F_I`` (3,) rad/s."""
    j = _inertia(J)
    w = _vec(omega, "omega")
    d = _vec(F_I, "F_I") - w
    return 0.5 * float(d @ j @ d) + 0.5 * float(w @ j @ w) + float(k_P) * attitude_potential(Q, K)


def vdot_paper(omega: ArrayLike, F_I: ArrayLike, k_D: float, k_I: float) -> float:
    """The paper's (19)-(20): ``-k_DI |omega|^2 - k_I |F_I - omega|^2`` (W), ``k_DI = k_D - k_I``."""
    w = _vec(omega, "omega")
    d = _vec(F_I, "F_I") - w
    return -(float(k_D) - float(k_I)) * float(w @ w) - float(k_I) * float(d @ d)


def dropped_term(Omega: ArrayLike, omega: ArrayLike, F_I: ArrayLike, J: ArrayLike) -> float:
    """``-F_I^T ((J Omega) x omega)`` (W): what the proof of Theorem 1 drops for the law (8)."""
    jw = _inertia(J) @ _vec(Omega, "Omega")
    return -float(_vec(F_I, "F_I") @ np.cross(jw, _vec(omega, "omega")))


def disturbance_term(omega: ArrayLike, F_I: ArrayLike, D: ArrayLike) -> float:
    """``(2 omega - F_I)^T D`` (W): Theorem 2's addition for a disturbance torque ``D`` (3,) N m."""
    return float((2.0 * _vec(omega, "omega") - _vec(F_I, "F_I")) @ _vec(D, "D"))


def vdot_true(
    variant: str,
    Omega: ArrayLike,
    omega: ArrayLike,
    F_I: ArrayLike,
    J: ArrayLike,
    k_D: float,
    k_I: float,
    D: ArrayLike | None = None,
) -> float:
    """The exact ``dV/dt`` (W) along the closed loop of ``variant`` (``"paper"`` | ``"corrected"``).

    ``vdot_paper`` + (``dropped_term`` for ``"paper"``) + (``disturbance_term`` if ``D`` is given).
    Valid for continuous-time ``F_I`` (7) without anti-windup holding it.
    """
    if variant not in ("paper", "corrected"):
        raise ValueError(f"variant: expected 'paper' or 'corrected', got {variant!r}")
    v = vdot_paper(omega, F_I, k_D, k_I)
    if variant == "paper":
        v += dropped_term(Omega, omega, F_I, J)
    if D is not None:
        v += disturbance_term(omega, F_I, D)
    return v


def vdot_upper_bound(omega: ArrayLike, F_I: ArrayLike, k_D: float, k_I: float, gamma: float) -> float:
    """Theorem 2's bound (25)-(26) (W): ``-k_DI|omega|^2 - k_I|F_I - omega|^2 + gamma |2 omega - F_I|``."""
    w = _vec(omega, "omega")
    f = _vec(F_I, "F_I")
    return vdot_paper(w, f, k_D, k_I) + float(gamma) * math.sqrt(float((2.0 * w - f) @ (2.0 * w - f)))


def theorem2_region(omega: ArrayLike, F_I: ArrayLike, k_D: float, k_I: float, gamma: float) -> dict[str, Any]:
    """Where ``(omega, F_I)`` lies with respect to Theorem 2's sets (module docstring).

    Returns ``{"in_paper_set_N": bool, "in_bounded_set_B": bool, "bound": float}``:
    ``N`` is the paper's (22) (``dV/dt <= 0`` guaranteed there), ``B`` its
    complement (bounded; the errors end up in the smallest ``V``-sublevel set
    containing it), ``bound`` the value of :func:`vdot_upper_bound`.
    """
    b = vdot_upper_bound(omega, F_I, k_D, k_I, gamma)
    return {"in_paper_set_N": b <= 0.0, "in_bounded_set_B": b > 0.0, "bound": b}
