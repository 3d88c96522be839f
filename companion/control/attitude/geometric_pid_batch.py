r"""The geometric PID of the paper, vectorised over N vehicles (for the batch plant's sweeps).

The scalar law is :class:`companion.control.attitude.geometric_pid.GeometricPID`
(``_law`` / ``update``); this is the same arithmetic on arrays with a leading
axis N (as ``sim_bridge.plant.batch`` is the scalar plant's), so a sweep of hundreds
of vehicles runs as one numpy step. Each vehicle may have its own gains and its own
variant; ``J`` is shared. The gains are checked by the scalar law's own
:func:`~companion.control.attitude.geometric_pid.validate_attitude_gains` (the scenario
loader's rules). Checked against the scalar law in
``tests/companion/test_geometric_pid_batch.py`` (to round-off, ~1e-12).

Per vehicle (paper numbering of the LaTeX source)::

    Q      = R_d^T R                                                   (3)
    omega  = Omega - Q^T Omega_d                                       (4)
    S_K(Q) = sum_i k_i (Q^T e_i) x e_i                                 (6)
    J dF_I/dt = -k_P S_K(Q) - k_D omega,  F_I(0) = 0                   (7)
    tau = k_I F_I - k_P S_K - k_D omega
          + J (Q^T dOmega_d - omega^ Q^T Omega_d) - (J Omega) x (Q^T Omega_d)   (8)
          [- (J Omega) x omega   for the "corrected" variant]

Discretisation as the scalar law: the torque of step ``k`` uses ``F_I[k]``,
then ``F_I[k+1] = F_I[k] + dt dF_I/dt`` (explicit Euler). No anti-windup: the
batch studies fly the wrench directly (nothing saturates), as the scalar law
with ``saturated=False``.

Shapes: ``R``, ``R_d`` (N, 3, 3) body FRD -> world NED; ``Omega``,
``Omega_d``, ``dOmega_d`` (N, 3) rad/s and rad/s^2 (body / desired body
frame); torque (N, 3) N m; ``F_I`` (N, 3) rad/s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.control.attitude.base import inertia_of
from companion.control.attitude.geometric_pid import validate_attitude_gains
from companion.control.attitude_reference import AttitudeReference

Array = NDArray[np.float64]


def _per_vehicle(x: ArrayLike, n: int, width: int | None, name: str) -> Array:
    a = np.asarray(x, dtype=float)
    shape = (n,) if width is None else (n, width)
    try:
        a = np.broadcast_to(a, shape).copy()
    except ValueError:
        raise ValueError(
            f"{name}: expected a scalar, {shape[1:] or 'one value'} or {shape}, got shape {a.shape}"
        ) from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite value(s)")
    return a


def _cross(a: Array, b: Array) -> Array:
    """Row-wise cross product of (N, 3) arrays (cheaper than np.cross for small N)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


class BatchGeometricPID:
    """N geometric PID/PD attitude laws (paper (7)-(8)) evaluated together.

    Args:
        J: shared inertia (3, 3) or its diagonal (3,), kg m^2, body FRD.
        n: number of vehicles N.
        K: (3,) or (N, 3) Lemma 1 weights (distinct, > 0).
        k_P: scalar or (N,) N m.  k_D: scalar or (N,) N m s.  k_I: scalar or (N,) N m s (0: PD).
        corrected: bool or (N,) bool: add ``-(J Omega) x omega`` (the "corrected" variant).

    Raises:
        ValueError: shapes, non-finite values, or gains violating the paper's
            conditions (``k_P > 0``, ``k_I >= 0``, ``k_D > k_I``, ``K`` distinct positive:
            :func:`validate_attitude_gains`, its message prefixed by the first vehicle's index).
    """

    def __init__(
        self,
        J: ArrayLike,
        n: int,
        K: ArrayLike,
        k_P: ArrayLike,
        k_D: ArrayLike,
        k_I: ArrayLike,
        corrected: ArrayLike | bool = True,
    ) -> None:
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"n: expected a vehicle count >= 1, got {n!r}")
        self.n = int(n)
        j = inertia_of(J)
        self.J = j
        self.J_inv = np.linalg.inv(j)
        self.K = _per_vehicle(K, self.n, 3, "K")
        self.k_P = _per_vehicle(k_P, self.n, None, "k_P")
        self.k_D = _per_vehicle(k_D, self.n, None, "k_D")
        self.k_I = _per_vehicle(k_I, self.n, None, "k_I")
        self.corrected = np.broadcast_to(np.asarray(corrected, dtype=bool), (self.n,)).copy()
        # The scalar law's checks, once per distinct gain set (a sweep has few).
        rows = np.column_stack((self.K, self.k_P, self.k_D, self.k_I))
        _, first = np.unique(rows, axis=0, return_index=True)
        for i in sorted(first.tolist()):
            try:
                validate_attitude_gains(self.K[i], self.k_P[i], self.k_D[i], self.k_I[i])
            except ValueError as exc:
                raise type(exc)(f"vehicle {i}: {exc}") from None
        self.F_I = np.zeros((self.n, 3))

    def reset(self) -> None:
        """``F_I = 0`` for every vehicle (paper (7))."""
        self.F_I = np.zeros((self.n, 3))

    def evaluate(
        self, R: Array, Omega: Array, R_d: Array, Omega_d: Array, dOmega_d: Array, F_I: Array
    ) -> tuple[Array, Array, Array, Array]:
        """Pure law: ``(tau (N, 3) N m, dF_I/dt (N, 3) rad/s^2, Q (N, 3, 3), omega (N, 3) rad/s)``."""
        Q = np.einsum("nki,nkj->nij", R_d, R)  # (3) Q = R_d^T R
        k1, k2, k3 = self.K[:, 0], self.K[:, 1], self.K[:, 2]
        S = np.stack(
            (k3 * Q[:, 2, 1] - k2 * Q[:, 1, 2], k1 * Q[:, 0, 2] - k3 * Q[:, 2, 0], k2 * Q[:, 1, 0] - k1 * Q[:, 0, 1]),
            axis=1,
        )  # (6), as the scalar law
        v = np.einsum("nji,nj->ni", Q, Omega_d)  # Q^T Omega_d
        p = np.einsum("nji,nj->ni", Q, dOmega_d)  # Q^T dOmega_d
        e = Omega - v  # (4)
        h = Omega @ self.J.T  # J Omega
        ff = (p - _cross(e, v)) @ self.J.T - _cross(h, v)  # (8) feed-forward
        g = -self.k_P[:, None] * S - self.k_D[:, None] * e
        dF = g @ self.J_inv.T  # (7)
        tau = self.k_I[:, None] * F_I + g + ff
        tau = tau - np.where(self.corrected[:, None], _cross(h, e), 0.0)  # correction -(J Omega) x omega
        return tau, dF, Q, e

    def update(
        self,
        R: Array,
        Omega: Array,
        R_d: Array,
        Omega_d: Array,
        dOmega_d: Array,
        dt: float,
        active: Array | None = None,
    ) -> Array:
        """Torque (N, 3) N m with ``F_I[k]``, then ``F_I += dt dF_I/dt`` (where ``active``, default all)."""
        if not dt > 0:
            raise ValueError(f"dt: must be > 0 (s), got {dt!r}")
        tau, dF, _, _ = self.evaluate(R, Omega, R_d, Omega_d, dOmega_d, self.F_I)
        step = dt * dF * (self.k_I > 0)[:, None]  # the PD keeps F_I = 0, as the scalar law
        if active is not None:
            step = np.where(np.asarray(active, dtype=bool)[:, None], step, 0.0)
        self.F_I = self.F_I + step
        return tau


def stack_references(refs: Sequence[AttitudeReference]) -> tuple[Array, Array, Array]:
    """``(R_d (N, 3, 3), Omega_d (N, 3), dOmega_d (N, 3))`` from N ``AttitudeReference`` values."""
    return (
        np.stack([r.R_d for r in refs]),
        np.stack([r.Omega_d for r in refs]),
        np.stack([r.dOmega_d for r in refs]),
    )
