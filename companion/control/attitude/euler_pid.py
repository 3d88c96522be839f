r"""Classic (non-geometric) ZYX Euler-angle PID attitude baseline.

The paper compares its law with "a classic non-geometric PID" (its ref.
plainPID) that diverges on its LGVI plant; the paper gives neither that law nor
its gains. This is the textbook form, per axis on ZYX Euler angles
``eta = (roll, pitch, yaw)`` (``R = Rz(yaw) Ry(pitch) Rx(roll)``, as
:func:`so3.euler_zyx_from_matrix`)::

    e      = eta_d - eta                     (roll and yaw wrapped, see below)
    de/dt  = W(eta_d) Omega_d - W(eta) Omega (Euler rates, exact derivative of e)
    tau    = J (Kp e + Ki int(e) dt + Kd de/dt)

with ``W`` the ZYX Euler-rate matrix (``d eta/dt = W(eta) Omega``)::

    W = [[1, sin(r) tan(p), cos(r) tan(p)],
         [0, cos(r),       -sin(r)       ],
         [0, sin(r)/cos(p), cos(r)/cos(p)]]

Rates "from Omega_d": the desired Euler rates come from the reference's body
rate through ``W(eta_d)``, not from differencing ``eta_d`` (which would spike
at the yaw seam). ``W`` is singular at pitch = +-90 deg (gimbal lock, one of
the defects the geometric law avoids); ``cos(pitch)`` is kept away from 0 by
``1e-6`` so the baseline returns a (huge) finite torque there, not inf/NaN.

Yaw wrapping, the point of the two names:

* ``"euler_pid"`` (``wrap_yaw=True``): ``e_yaw = wrap(psi_d - psi)`` in (-pi, pi].
* ``"euler_pid_unwrapped"``: ``e_yaw = psi_d - psi`` with both angles in
  (-pi, pi] as the attitude gives them. When ``psi_d`` crosses +-pi (the helix
  heading ``psi_d = w t + pi/2`` does every period), the error jumps by 2 pi and
  the vehicle turns the long way round (about 360 deg), and the integrator
  takes the jump in. This reproduces the kind of failure the paper reports for
  its classic PID. The roll error is always wrapped (roll near +-180 deg is
  inverted flight, outside this baseline's use); pitch is in [-90, 90] deg.

Gains (the paper gives none): by default matched to the geometric PID so
that the linearisation about hover (``R = R_d``, small errors) of the
closed loop has the same characteristic polynomial per axis
(:meth:`EulerPID.matched_to_geometric`). About ``Q = I`` the geometric law is
``S_K ~ (tr K I - K) x`` (``x`` the rotation vector of ``Q``), so per axis ``i``
with ``c_i = tr K - k_i`` and ``J_i`` the principal inertia::

    s^3 + (k_D/J_i) s^2 + (k_P c_i + k_I k_D / J_i)/J_i s + k_I k_P c_i / J_i^2 = 0

and the Euler PID gives ``s^3 + Kd s^2 + Kp s + Ki``; hence::

    Kd_i = k_D / J_i,   Kp_i = (k_P c_i + k_I k_D / J_i) / J_i,   Ki_i = k_I k_P c_i / J_i^2.

(For a non-diagonal ``J`` its diagonal is used.) With the paper-helix gains
this is ``Kp = (391, 364, 176) s^-2``, ``Ki = (1249, 1120, 401) s^-3``,
``Kd = (30.5, 29.6, 18.2) s^-1`` (roll, pitch, yaw).

Anti-windup: the integral of ``e`` is frozen while ``saturated`` (the
allocator flag is one bool; freezing is PX4-like in spirit and simplest).
Discretisation: explicit Euler as the geometric PID (torque of step ``k``
uses the integral before the step).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.control.attitude.base import AttitudeDiagnostics, as_rotation, as_vector3, attitude_error, inertia_of
from geopid.so3 import wrap_angle as _wrap

Array = NDArray[np.float64]

_COS_PITCH_MIN = 1e-6


def _euler_and_rates(
    r: Sequence[Sequence[float]], w: Sequence[float]
) -> tuple[float, float, float, float, float, float]:
    """ZYX angles ``(roll, pitch, yaw)`` of ``r`` (rows) and their rates for body rate ``w``."""
    pitch = -math.asin(max(-1.0, min(1.0, r[2][0])))
    roll = math.atan2(r[2][1], r[2][2])
    yaw = math.atan2(r[1][0], r[0][0])
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    if abs(cp) < _COS_PITCH_MIN:
        cp = _COS_PITCH_MIN
    tp = math.sin(pitch) / cp
    w0, w1, w2 = w
    droll = w0 + sr * tp * w1 + cr * tp * w2
    dpitch = cr * w1 - sr * w2
    dyaw = (sr * w1 + cr * w2) / cp
    return roll, pitch, yaw, droll, dpitch, dyaw


class EulerPID:
    """ZYX Euler-angle PID (see the module docstring); torque ``J (Kp e + Ki int e + Kd de)``.

    Args:
        J: inertia (3, 3) / (3,) kg m^2 or an ``Airframe``.
        Kp: (3,) per-axis proportional gains (s^-2), roll, pitch, yaw.
        Ki: (3,) integral gains (s^-3), >= 0.
        Kd: (3,) derivative gains (s^-1).
        wrap_yaw: wrap the yaw error to (-pi, pi] (``"euler_pid"``) or not
            (``"euler_pid_unwrapped"``).
        name: reported in diagnostics.

    State: ``integral`` (3,) rad s (integral of the Euler error).

    Raises:
        ValueError: gains not finite, negative, or the wrong shape; bad inertia.
    """

    def __init__(
        self,
        J: Any,
        Kp: ArrayLike,
        Ki: ArrayLike,
        Kd: ArrayLike,
        wrap_yaw: bool = True,
        name: str | None = None,
    ) -> None:
        j = inertia_of(J)
        self.J: Array = j.copy()
        self.J.setflags(write=False)
        gains = []
        for label, g in (("Kp", Kp), ("Ki", Ki), ("Kd", Kd)):
            v = as_vector3(g, f"EulerPID {label}")
            if np.any(v < 0.0):
                raise ValueError(f"EulerPID {label}: gains must be >= 0, got {v.tolist()}")
            gains.append(tuple(float(x) for x in v))
        if any(x <= 0.0 for x in gains[0]) or any(x <= 0.0 for x in gains[2]):
            raise ValueError(f"EulerPID: Kp and Kd must be > 0 on every axis, got Kp={gains[0]}, Kd={gains[2]}")
        self.Kp, self.Ki, self.Kd = gains
        self.wrap_yaw = bool(wrap_yaw)
        self.name = name if name is not None else ("euler_pid" if self.wrap_yaw else "euler_pid_unwrapped")
        self._j = tuple(float(x) for x in j.ravel())
        self._int = [0.0, 0.0, 0.0]
        self._last: tuple[Any, ...] | None = None

    @classmethod
    def matched_to_geometric(
        cls,
        J: Any,
        K: Sequence[float] | ArrayLike,
        k_P: float,
        k_D: float,
        k_I: float,
        wrap_yaw: bool = True,
        name: str | None = None,
    ) -> EulerPID:
        """Gains whose hover linearisation matches the geometric PID's (module docstring).

        ``K``, ``k_P``, ``k_D``, ``k_I`` are the geometric gains (checked as
        for the geometric PID: Lemma 1 / Theorem 1).
        """
        from companion.control.attitude.geometric_pid import validate_attitude_gains

        (k1, k2, k3), kp, kd, ki = validate_attitude_gains(K, k_P, k_D, k_I)
        jd = np.diag(inertia_of(J))
        c = np.array((k2 + k3, k1 + k3, k1 + k2))
        Kd = kd / jd
        Kp = (kp * c + ki * kd / jd) / jd
        Ki = ki * kp * c / jd**2
        return cls(J, Kp, Ki, Kd, wrap_yaw=wrap_yaw, name=name)

    @property
    def integral(self) -> Array:
        """Integral of the Euler-angle error (3,), rad s (roll, pitch, yaw)."""
        return np.array(self._int)

    def reset(self) -> None:
        """Zero the integral; forget ``last``."""
        self._int = [0.0, 0.0, 0.0]
        self._last = None

    def _law(self, R: Any, Omega: Any, ref: Any, integ: Sequence[float]) -> tuple[Any, ...]:
        try:
            if R.shape != (3, 3) or Omega.shape != (3,) or ref.R_d.shape != (3, 3) or ref.Omega_d.shape != (3,):
                raise ValueError
            r = R.tolist()
            rd = ref.R_d.tolist()
            w = Omega.tolist()
            wd = ref.Omega_d.tolist()
        except (AttributeError, ValueError, TypeError):
            if not all(hasattr(ref, f) for f in ("R_d", "Omega_d")):
                raise ValueError(f"ref: expected an AttitudeReference (R_d, Omega_d, dOmega_d), got {ref!r}") from None
            r = as_rotation(R, "R").tolist()
            rd = as_rotation(ref.R_d, "ref.R_d").tolist()
            w = as_vector3(Omega, "Omega").tolist()
            wd = as_vector3(ref.Omega_d, "ref.Omega_d").tolist()
        roll, pitch, yaw, droll, dpitch, dyaw = _euler_and_rates(r, w)
        roll_d, pitch_d, yaw_d, droll_d, dpitch_d, dyaw_d = _euler_and_rates(rd, wd)
        e0 = _wrap(roll_d - roll)
        e1 = pitch_d - pitch
        e2 = _wrap(yaw_d - yaw) if self.wrap_yaw else yaw_d - yaw
        de0, de1, de2 = droll_d - droll, dpitch_d - dpitch, dyaw_d - dyaw
        kp, ki, kd = self.Kp, self.Ki, self.Kd
        i0, i1, i2 = integ
        ap = (kp[0] * e0, kp[1] * e1, kp[2] * e2)
        ai = (ki[0] * i0, ki[1] * i1, ki[2] * i2)
        ad = (kd[0] * de0, kd[1] * de1, kd[2] * de2)
        j = self._j

        def jm(a: tuple[float, float, float]) -> tuple[float, float, float]:
            return (
                j[0] * a[0] + j[1] * a[1] + j[2] * a[2],
                j[3] * a[0] + j[4] * a[1] + j[5] * a[2],
                j[6] * a[0] + j[7] * a[1] + j[8] * a[2],
            )

        tp, ti, td = jm(ap), jm(ai), jm(ad)
        tau = (tp[0] + ti[0] + td[0], tp[1] + ti[1] + td[1], tp[2] + ti[2] + td[2])
        if not math.isfinite(tau[0] + tau[1] + tau[2]):
            raise ValueError("EulerPID: non-finite torque; inputs R, Omega or ref contain NaN/inf")
        return tau, (e0, e1, e2), tp, ti, td, (roll, pitch, yaw), (roll_d, pitch_d, yaw_d), r, rd, w, wd

    def evaluate(self, R: ArrayLike, Omega: ArrayLike, ref: Any, integral: ArrayLike) -> tuple[Array, Array]:
        """Pure form: ``(tau (3,) N m, d integral/dt = e (3,) rad)`` for a given integral state."""
        out = self._law(
            np.asarray(R, dtype=float),
            np.asarray(Omega, dtype=float),
            ref,
            [float(x) for x in as_vector3(integral, "integral")],
        )
        return np.array(out[0]), np.array(out[1])

    def update(self, R: Array, Omega: Array, ref: Any, dt: float, saturated: bool = False) -> Array:
        """Torque (3,) N m, body FRD; see :class:`~companion.control.attitude.base.AttitudeController`.

        Raises:
            ValueError: bad shapes, non-finite inputs, ``dt`` not finite > 0.
        """
        if not 0.0 < dt < math.inf:
            raise ValueError(f"dt: must be finite and > 0 (s), got {dt!r}")
        integ = self._int
        out = self._law(R, Omega, ref, integ)
        e = out[1]
        if not saturated:
            self._int = [integ[0] + dt * e[0], integ[1] + dt * e[1], integ[2] + dt * e[2]]
        self._last = (out, integ, bool(saturated))
        return np.array(out[0])

    @property
    def integrator_used(self) -> Array | None:
        """The integral (3,) the latest ``update`` used for its torque (= ``last.integrator``), None before one."""
        return None if self._last is None else np.array(self._last[1])

    @property
    def last(self) -> AttitudeDiagnostics | None:
        """Diagnostics of the latest ``update`` (built on demand), ``None`` before one."""
        if self._last is None:
            return None
        (tau, e, tp, ti, td, eta, eta_d, r, rd, w, wd), integ, sat = self._last
        q, omega, angle = attitude_error(rd, r, wd, w)
        return AttitudeDiagnostics(
            controller=self.name,
            Q=q,
            angle_error=angle,
            omega=omega,
            S_K=None,
            tau=np.array(tau),
            terms={"P": np.array(tp), "I": np.array(ti), "D": np.array(td)},
            integrator=np.array(integ),
            integrating=(not sat, not sat, not sat),
            extra={"euler": np.array(eta), "euler_d": np.array(eta_d), "euler_error": np.array(e)},
        )

    def __repr__(self) -> str:
        return f"EulerPID(name={self.name!r}, Kp={self.Kp}, Ki={self.Ki}, Kd={self.Kd}, wrap_yaw={self.wrap_yaw})"
