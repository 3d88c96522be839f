r"""Rotation integrators on a torque-free tumbling rigid body: the paper's scheme, the implicit LGVI, RK4.

* ``"paper"``: :class:`sim_bridge.plant.rotation.PaperExplicit`, the paper's
  section 5.1 (``R_{k+1} = R_k F_k``, ``F_k = exp(h Omega_k^)``,
  ``J Omega_{k+1} = F_k^T J Omega_k + h tau_k``).
* ``"lgvi"``: :class:`sim_bridge.plant.rotation.LieGroupVariational`, Lee, Leok
  & McClamroch 2005 (implicit, symplectic).
* ``"rk4"``: :class:`RigidBodyRK4` (here): classical 4th-order Runge-Kutta on
  ``(R, Omega)`` as 12 numbers, ``dR/dt = R Omega^``, ``J dOmega/dt = (J Omega) x Omega + tau``
  (paper (1)-(2)), no re-projection onto SO(3), torque held over the step.

All three are written on Python floats (``step_floats``), so the cost per step
compares like with like (the plant's hot path is the same style).

:func:`drift_run` integrates ``Omega_0 = (1, 2, 3)`` rad/s, ``R_0 = I``,
``tau = 0``, ``h = 0.01`` s on the paper's inertia and records against time:
the relative kinetic-energy error ``|E - E_0| / E_0`` (``E = Omega^T J Omega / 2``),
the relative spatial angular-momentum error ``|R J Omega - pi_0| / |pi_0|`` and
the orthogonality error ``max |R^T R - I|``. For the free rigid body the exact
flow conserves all three.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_bridge.plant.rotation import LieGroupVariational, PaperExplicit

Array = NDArray[np.float64]

J_PAPER = (0.0820, 0.0845, 0.1377)  # paper section 5.2, kg m^2 (diagonal)
OMEGA0 = (1.0, 2.0, 3.0)  # rad/s, the brief's tumbling body


class RigidBodyRK4:
    """Classical RK4 for ``dR/dt = R Omega^``, ``J dOmega/dt = (J Omega) x Omega + tau`` (diagonal ``J``).

    ``R`` is integrated as 9 free numbers: it leaves SO(3) by the method's
    truncation error (no re-projection, on purpose: that is what is measured).

    Args:
        inertia: the diagonal (3,) of ``J`` (kg m^2, body principal axes).
    """

    name = "rk4"

    def __init__(self, inertia: ArrayLike) -> None:
        j = np.asarray(inertia, dtype=float)
        if j.shape == (3, 3):
            if np.count_nonzero(j - np.diag(np.diag(j))):
                raise ValueError("RigidBodyRK4: diagonal inertia only (principal axes)")
            j = np.diag(j)
        if j.shape != (3,) or not np.all(j > 0):
            raise ValueError(f"inertia: expected 3 positive principal moments (kg m^2), got {inertia!r}")
        self.j = tuple(float(x) for x in j)

    def _f(
        self, r: Sequence[float], w: Sequence[float], tau: Sequence[float]
    ) -> tuple[tuple[float, ...], tuple[float, float, float]]:
        """Vector field: ``(R Omega^ as 9 entries, dOmega/dt)``."""
        j0, j1, j2 = self.j
        w0, w1, w2 = w
        # R Omega^: row i of R times hat(w) = (r_i1 w2 - r_i2 w1, r_i2 w0 - r_i0 w2, r_i0 w1 - r_i1 w0)
        dr = []
        for i in range(3):
            a, b, c = r[3 * i], r[3 * i + 1], r[3 * i + 2]
            dr += [b * w2 - c * w1, c * w0 - a * w2, a * w1 - b * w0]
        h0, h1, h2 = j0 * w0, j1 * w1, j2 * w2
        dw = ((h1 * w2 - h2 * w1 + tau[0]) / j0, (h2 * w0 - h0 * w2 + tau[1]) / j1, (h0 * w1 - h1 * w0 + tau[2]) / j2)
        return tuple(dr), dw

    def step_floats(
        self, r: Sequence[float], w: Sequence[float], tau: Sequence[float], h: float
    ) -> tuple[tuple[float, ...], tuple[float, float, float]]:
        """One RK4 step: ``r`` 9 row-major entries of ``R``, ``w`` Omega (rad/s), ``tau`` (N m), ``h`` (s)."""
        f = self._f
        k1r, k1w = f(r, w, tau)
        hh = 0.5 * h
        k2r, k2w = f([a + hh * b for a, b in zip(r, k1r)], [a + hh * b for a, b in zip(w, k1w)], tau)
        k3r, k3w = f([a + hh * b for a, b in zip(r, k2r)], [a + hh * b for a, b in zip(w, k2w)], tau)
        k4r, k4w = f([a + h * b for a, b in zip(r, k3r)], [a + h * b for a, b in zip(w, k3w)], tau)
        s = h / 6.0
        r1 = tuple(a + s * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(r, k1r, k2r, k3r, k4r))
        w1 = tuple(a + s * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(w, k1w, k2w, k3w, k4w))
        return r1, w1  # type: ignore[return-value]


def make_integrators(inertia: ArrayLike = J_PAPER) -> dict[str, Any]:
    """``{"paper": PaperExplicit, "lgvi": LieGroupVariational, "rk4": RigidBodyRK4}`` for ``J``."""
    return {"paper": PaperExplicit(inertia), "lgvi": LieGroupVariational(inertia), "rk4": RigidBodyRK4(inertia)}


@dataclass
class DriftResult:
    """Drift of one integrator against time (records every ``every`` steps).

    Attributes:
        t: (M,) s. energy: (M,) relative |E - E0|/E0. momentum: (M,) relative
        |pi - pi0|/|pi0| (spatial, R J Omega). ortho: (M,) max |R^T R - I|.
        us_per_step: wall-clock cost of one ``step_floats`` (microseconds, best of 3).
    """

    name: str
    t: Array
    energy: Array
    momentum: Array
    ortho: Array
    us_per_step: float


def _invariants(r: Sequence[float], w: Sequence[float], j: Sequence[float]) -> tuple[float, Array, float]:
    R = np.array(r).reshape(3, 3)
    jw = np.array(j) * np.array(w)
    return 0.5 * float(np.dot(w, jw)), R @ jw, float(np.max(np.abs(R.T @ R - np.eye(3))))


def drift_run(
    integrator: Any,
    T: float,
    h: float = 0.01,
    omega0: Sequence[float] = OMEGA0,
    inertia: Sequence[float] = J_PAPER,
    every: int = 10,
) -> DriftResult:
    """Integrate the torque-free body for ``T`` s at step ``h``; see the module docstring."""
    r: Sequence[float] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    w: Sequence[float] = tuple(float(x) for x in omega0)
    tau = (0.0, 0.0, 0.0)
    e0, p0, _ = _invariants(r, w, inertia)
    n = int(round(T / h))
    ts, es, ps, os_ = [0.0], [0.0], [0.0], [0.0]
    step = integrator.step_floats
    for k in range(1, n + 1):
        r, w = step(r, w, tau, h)
        if k % every == 0 or k == n:
            e, p, o = _invariants(r, w, inertia)
            ts.append(k * h)
            es.append(abs(e - e0) / e0)
            ps.append(float(np.linalg.norm(p - p0) / np.linalg.norm(p0)))
            os_.append(o)
    cost = time_per_step(integrator, h, omega0)
    return DriftResult(integrator.name, np.array(ts), np.array(es), np.array(ps), np.array(os_), cost)


def time_per_step(
    integrator: Any, h: float = 0.01, omega0: Sequence[float] = OMEGA0, n: int = 2000, repeats: int = 3
) -> float:
    """Microseconds per ``step_floats`` call (best of ``repeats`` runs of ``n`` steps)."""
    best = math.inf
    for _ in range(repeats):
        r: Sequence[float] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        w: Sequence[float] = tuple(float(x) for x in omega0)
        tau = (0.0, 0.0, 0.0)
        step = integrator.step_floats
        t0 = time.perf_counter()
        for _ in range(n):
            r, w = step(r, w, tau, h)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def integrator_study(T: float, h: float = 0.01) -> dict[str, DriftResult]:
    """:func:`drift_run` for the three integrators over ``T`` s."""
    return {name: drift_run(integ, T, h) for name, integ in make_integrators().items()}
