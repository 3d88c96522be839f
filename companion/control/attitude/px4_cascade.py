"""Adapter: PX4's attitude cascade (``geopid.px4.cascade.Px4Cascade``) behind the attitude interface.

Not a reimplementation: the law is the PX4 engineer's
:class:`geopid.px4.cascade.Px4Cascade` (quaternion attitude P with yaw weight,
PX4 ``mc_att_control``, then the body-rate PID with allocator anti-windup, PX4
``mc_rate_control``, PX4 default gains, normalized torque scaled to N m for the
airframe). It already has ``update(R, omega, ref, dt, saturated) -> torque``;
this adapter adds what the companion's interface also promises: a ``name``, the
:class:`~companion.control.attitude.base.AttitudeDiagnostics` record ``last``
(with the paper's error quantities ``Q`` and ``omega`` for comparable logs)
and a pass-through ``reset``.

Frames and units: ``R`` body FRD to world NED, ``Omega`` rad/s body, torque
N m body. ``dOmega_d`` is not used (PX4 has no angular-acceleration feed-forward).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.control.attitude.base import AttitudeDiagnostics, attitude_error

Array = NDArray[np.float64]


class Px4CascadeAttitude:
    """PX4 cascade attitude law (``geopid.px4.cascade.Px4Cascade``) for ``airframe``.

    Args:
        airframe: a ``mixer.Airframe`` (the torque scale comes from its geometry).
        name: reported in diagnostics.
        **kwargs: passed to ``Px4Cascade`` (``attitude_gains``, ``rate_gains``,
            ``torque_scaling``, ``feedforward``, ``dgyro_cutoff_hz``).

    Attributes:
        cascade: the wrapped ``Px4Cascade`` (for its gain setters).

    Raises:
        ValueError: ``airframe`` is not an ``Airframe`` (a bare inertia has no rotors
            to scale PX4's normalized torque with).
    """

    def __init__(self, airframe: Any, name: str = "px4_cascade", **kwargs: Any) -> None:
        from geopid.px4.cascade import Px4Cascade
        from mixer.airframe import Airframe

        if not isinstance(airframe, Airframe):
            raise ValueError(
                "px4_cascade: needs a mixer.Airframe (its rotor geometry scales PX4's normalized torque "
                f"to N m), got {type(airframe).__name__}"
            )
        self.cascade = Px4Cascade(airframe, **kwargs)
        self.name = name
        self._last: tuple[Any, ...] | None = None

    @property
    def integral(self) -> Array:
        """PX4 rate-loop integral (3,), normalized torque."""
        return self.cascade.rate.integral

    def reset(self) -> None:
        """Zero the rate integral and derivative filter; forget ``last``."""
        self.cascade.reset()
        self._last = None

    def update(self, R: Array, Omega: Array, ref: Any, dt: float, saturated: bool = False) -> Array:
        """Torque (3,) N m, body FRD (``Px4Cascade.update``); ``saturated`` may also be the
        allocator's unallocated torque (3,) (PX4's per-axis saturation signs).

        Raises:
            ValueError: bad shapes, non-rotation ``R``/``R_d``, non-finite input, ``dt`` <= 0.
        """
        integ = self.cascade.rate.integral
        tau = self.cascade.update(R, Omega, ref, dt, saturated)
        self._last = (
            np.array(R, dtype=float),
            np.array(Omega, dtype=float),
            ref,
            tau.copy(),
            integ,
            self.cascade.rate_setpoint,
            self.cascade.normalized_torque,
            saturated,
        )
        return tau

    @property
    def integrator_used(self) -> Array | None:
        """PX4's rate integral (3,) the latest ``update`` used (= ``last.integrator``), None before one."""
        return None if self._last is None else self._last[4]

    @property
    def last(self) -> AttitudeDiagnostics | None:
        """Diagnostics of the latest ``update``, ``None`` before one."""
        if self._last is None:
            return None
        r, w, ref, tau, integ, rate_sp, u, sat = self._last
        q, omega, angle = attitude_error(ref.R_d, r, ref.Omega_d, w)
        held = bool(np.any(sat)) if not isinstance(sat, bool) else sat
        return AttitudeDiagnostics(
            controller=self.name,
            Q=q,
            angle_error=angle,
            omega=omega,
            S_K=None,
            tau=tau,
            terms={"rate_pid": tau},
            integrator=integ,
            integrating=(not held, not held, not held),
            extra={"rate_setpoint": rate_sp, "normalized_torque": u},
        )

    def __repr__(self) -> str:
        return f"Px4CascadeAttitude(name={self.name!r})"
