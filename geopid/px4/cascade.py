"""PX4 attitude cascade as one attitude controller: quaternion P -> rate PID -> torque (N m).

``Px4Cascade`` chains :class:`~geopid.px4.attitude_control.AttitudeControl` (PX4
``mc_att_control``) and :class:`~geopid.px4.rate_control.RateControl` (PX4
``mc_rate_control`` / ``src/lib/rate_control``) and scales the normalized torque to
N m for one airframe (:func:`geopid.px4.thrust_mapping.torque_scale`). It follows
the companion's attitude-controller interface (docs/ARCHITECTURE.md section 11)::

    update(R, omega, ref, dt, saturated=False) -> torque (3,)

so the paper study can fly it next to the geometric PID on the same plant.

Choices, each a PX4 fact or a stated substitute:

* Both loops run every call at the caller's ``dt``. PX4 runs the rate loop faster
  than the attitude loop; at the paper's 100 Hz both are well inside their bandwidth
  (rate loop about 27 rad/s on roll and pitch and 7 rad/s on yaw with the default
  gains and the ``"px4"`` torque scale on the paper's quad; ``MC_*RATE_P`` times the
  scale over the inertia).
* The derivative term's angular acceleration is the finite difference of the
  measured rate, low-passed at ``IMU_DGYRO_CUTOFF`` (PX4 ``VehicleAngularVelocity``
  differentiates the filtered gyro and low-passes the result the same way). The
  first call has no derivative (zero).
* Reference feed-forward (``feedforward``): PX4 accepts only a yaw rate with an
  attitude set-point. ``"yaw"`` (default) feeds the world-z component of the
  reference angular velocity, ``e3 . (R_d Omega_d)``, as PX4's ``yawspeed_setpoint``;
  ``"body"`` feeds the whole reference rate, moved into the current body frame as
  ``Q^T Omega_d = R^T R_d Omega_d`` (the paper's error convention (4)), before the
  rate limit; ``"none"`` feeds nothing. ``dOmega_d`` is never used: PX4 has no
  angular-acceleration feed-forward.
* Saturation (PX4 ``setSaturationStatus``): ``saturated`` may be a bool or the
  allocator's unallocated torque (3,) (demanded minus delivered, N m or normalized,
  only signs matter). With the vector, an axis is saturated positive where it is > 0
  and negative where < 0, exactly as ``MulticopterRateControl`` derives it. With a
  bool (the contract's ``AllocationResult.saturated``), the direction per axis is
  taken from the sign of the previous output torque, the command that saturated.
  The flags apply to this call's integral update and are replaced on every call.
* No clipping: the torque may exceed the airframe's scale (PX4's rate output is not
  clipped either; the allocator desaturates).
"""

from __future__ import annotations

import math
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geopid.px4._checks import finite_vector, time_step
from geopid.px4.attitude_control import AttitudeControl, AttitudeGains
from geopid.px4.rate_control import RateControl, RateGains
from geopid.px4.thrust_mapping import TorqueScaling, torque_scale
from geopid.so3 import quat_from_matrix
from mixer.airframe import Airframe

Array = NDArray[np.float64]
Feedforward = Literal["yaw", "body", "none"]

# PX4 IMU_DGYRO_CUTOFF default (Hz): low-pass of the angular acceleration for the D term.
IMU_DGYRO_CUTOFF = 20.0

_EYE = np.eye(3)


class AttitudeReferenceLike(Protocol):
    """What :meth:`Px4Cascade.update` reads from ``ref`` (duck-typed, e.g. the companion's
    ``AttitudeReference``): ``R_d`` (3, 3) body->world, ``Omega_d`` (3,) rad/s in the desired
    body frame, ``dOmega_d`` (3,) rad/s^2 (unused here)."""

    R_d: ArrayLike
    Omega_d: ArrayLike
    dOmega_d: ArrayLike


def _rotation(x: ArrayLike, name: str) -> Array:
    m = np.asarray(x, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"{name}: expected shape (3, 3), got {m.shape}")
    # Sum first: a NaN or inf anywhere makes it non-finite, at a fraction of np.all's cost.
    if not math.isfinite(float(m.sum())):
        raise ValueError(f"{name}: must be finite")
    det = (
        m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
        - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
        + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
    )
    if float(np.max(np.abs(m.T @ m - _EYE))) > 1e-5 or det <= 0.0:
        raise ValueError(f"{name}: not a rotation matrix (orthonormal, det +1)")
    return m


class Px4Cascade:
    """PX4-style attitude controller producing body torque in N m for ``airframe``.

    Args:
        airframe: gives the torque scale (N m per unit normalized torque).
        attitude_gains: PX4 ``mc_att_control`` parameters (defaults are PX4's).
        rate_gains: PX4 ``mc_rate_control`` parameters (defaults are PX4's).
        torque_scaling: ``"px4"`` or ``"max"``, see :mod:`geopid.px4.thrust_mapping`.
        feedforward: ``"yaw"`` (PX4), ``"body"`` or ``"none"`` (module docstring).
        dgyro_cutoff_hz: angular-acceleration low-pass cut-off (Hz, 0 = none).

    Attributes ``attitude`` and ``rate`` are the two laws, for their setters.
    """

    def __init__(
        self,
        airframe: Airframe,
        attitude_gains: AttitudeGains | None = None,
        rate_gains: RateGains | None = None,
        torque_scaling: TorqueScaling = "px4",
        feedforward: Feedforward = "yaw",
        dgyro_cutoff_hz: float = IMU_DGYRO_CUTOFF,
    ) -> None:
        if feedforward not in ("yaw", "body", "none"):
            raise ValueError(f"feedforward must be 'yaw', 'body' or 'none', got {feedforward!r}")
        cutoff = float(dgyro_cutoff_hz)
        if not math.isfinite(cutoff) or cutoff < 0.0:
            raise ValueError(f"dgyro_cutoff_hz must be finite and >= 0, got {dgyro_cutoff_hz!r}")
        self.attitude = AttitudeControl(attitude_gains)
        self.rate = RateControl(rate_gains)
        self._scale = torque_scale(airframe, torque_scaling)
        self._feedforward: Feedforward = feedforward
        self._dgyro_cutoff = cutoff
        self._omega_prev: Array | None = None
        self._angular_accel = np.zeros(3)
        self._u_prev = np.zeros(3)
        self._rate_sp = np.zeros(3)

    @property
    def torque_scale(self) -> Array:
        """N m per unit normalized torque (3,), body FRD."""
        return self._scale.copy()

    @property
    def rate_setpoint(self) -> Array:
        """Body-rate set-point of the last call (3,), rad/s."""
        return self._rate_sp.copy()

    @property
    def normalized_torque(self) -> Array:
        """PX4 normalized torque of the last call (3,)."""
        return self._u_prev.copy()

    def reset(self) -> None:
        """Zero the rate integral and the derivative filter (as on disarm)."""
        self.rate.reset_integral()
        self._omega_prev = None
        self._angular_accel = np.zeros(3)
        self._u_prev = np.zeros(3)
        self._rate_sp = np.zeros(3)

    def update(
        self,
        R: ArrayLike,
        omega: ArrayLike,
        ref: AttitudeReferenceLike,
        dt: float,
        saturated: bool | ArrayLike = False,
    ) -> Array:
        """Torque (N m, body FRD, shape (3,)) tracking ``ref``; the attitude-controller interface.

        Args:
            R: attitude (3, 3), body FRD to world NED.
            omega: body rates (3,), rad/s, FRD.
            ref: object with ``R_d`` (3, 3), ``Omega_d`` (3,) rad/s (desired body frame),
                ``dOmega_d`` (3,) (ignored).
            dt: step (s, > 0).
            saturated: allocator feedback from the previous step, bool or the
                unallocated torque (3,); see the module docstring.
        """
        return self.update_setpoint(R, omega, ref.R_d, ref.Omega_d, dt, saturated)

    def update_setpoint(
        self,
        R: ArrayLike,
        omega: ArrayLike,
        R_d: ArrayLike,
        omega_d_ff: ArrayLike,
        dt: float,
        saturated: bool | ArrayLike = False,
    ) -> Array:
        """As :meth:`update` with the reference given explicitly (``R_d`` (3, 3), ``omega_d_ff`` (3,) rad/s
        in the desired body frame)."""
        r = _rotation(R, "R")
        r_d = _rotation(R_d, "R_d")
        w = finite_vector(omega, "omega (rad/s)")
        w_d = finite_vector(omega_d_ff, "Omega_d (rad/s)")
        h = time_step(dt)
        self._set_saturation(saturated)

        yawspeed = None
        body_ff = None
        if self._feedforward == "yaw":
            # World-z component of the reference angular velocity R_d Omega_d.
            yawspeed = float(r_d[2, :] @ w_d)
        elif self._feedforward == "body":
            body_ff = r.T @ (r_d @ w_d)
        rate_sp = self.attitude.update(quat_from_matrix(r), quat_from_matrix(r_d), yawspeed, body_ff)

        u = self.rate.update(w, rate_sp, self._angular_acceleration(w, h), h)
        self._rate_sp = rate_sp
        self._u_prev = u
        return u * self._scale

    def _set_saturation(self, saturated: bool | ArrayLike) -> None:
        if isinstance(saturated, (bool, np.bool_)):
            if saturated:
                self.rate.set_saturation_status(self._u_prev > 0.0, self._u_prev < 0.0)
            else:
                self.rate.set_saturation_status(np.zeros(3, bool), np.zeros(3, bool))
        else:
            self.rate.set_saturation_from_unallocated(finite_vector(saturated, "unallocated torque"))

    def _angular_acceleration(self, w: Array, dt: float) -> Array:
        if self._omega_prev is not None:
            raw = (w - self._omega_prev) / dt
            if self._dgyro_cutoff > 0.0:
                tau = 1.0 / (2.0 * math.pi * self._dgyro_cutoff)
                self._angular_accel = self._angular_accel + dt / (dt + tau) * (raw - self._angular_accel)
            else:
                self._angular_accel = raw
        self._omega_prev = w
        return self._angular_accel
