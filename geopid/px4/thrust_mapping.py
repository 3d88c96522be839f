"""PX4 normalized thrust and torque set-points to SI units for one airframe.

PX4's multicopter controllers do not speak Newtons. The rate controller
publishes ``vehicle_torque_setpoint`` and the position/attitude controllers
``vehicle_thrust_setpoint``, both *normalized*; the control allocator turns
them into rotor set-points with a normalized pseudo-inverse of the
effectiveness matrix (PX4
``src/modules/control_allocator/ControlAllocation/ControlAllocationPseudoInverse.cpp``,
``updateControlAllocationMatrixScale`` and ``normalizeControlAllocationMatrix``).
To fly those set-points on a plant that takes a wrench (N, N m) we need the
linear map PX4's allocator implies. This module is that map, both ways.

Collective thrust (body FRD, positive along body ``-z``)::

    thrust_N = normalized * max_total_thrust        normalized in [0, 1]

``max_total_thrust`` is the sum over rotors of ``ct`` times the rotor axis'
``-z`` component (:attr:`mixer.Airframe.max_total_thrust`). This is exactly
PX4's thrust normalisation: for rotors that all point along ``-z`` its scale
``norm_sum / num_non_zero_thrust`` makes a collective of 1 ask every rotor for
full normalized thrust. The map is linear in *rotor thrust*; the motor curve
``THR_MDL_FAC`` (thrust versus ESC command) is applied later by the mixer
(``mixer.thrust_curve``), as PX4 applies it in the output driver. Hover thrust
(PX4 ``MPC_THR_HOVER``) for an airframe is therefore
``weight / max_total_thrust``.

Torque (body FRD, N m), per axis ``i``::

    torque_Nm[i] = normalized[i] * torque_scale[i]

with two documented choices of ``torque_scale`` (N m per unit normalized torque):

* ``"px4"`` (the default): the inverse of PX4's allocation scale. Roll and pitch
  share ``1 / max(s_roll, s_pitch)``, ``s_axis = sqrt(|M_axis|^2 / (n_axis / 2))``
  over the column ``M_axis`` of the pseudo-inverse ``M = pinv(B)`` and its
  ``n_axis`` non-zero entries; yaw is ``1 / max(M_yaw)``. With this scale a
  normalized torque asks the rotors for the same thrust changes PX4 would ask
  for on the same geometry, so PX4's default rate gains (``MC_*RATE_P`` etc.,
  tuned in normalized units) keep the meaning they have on a real PX4 vehicle.
  On the paper's quad-X (arm 0.3 m, ``ct`` 25 N, ``km`` 0.05 m) it is
  ``(15.0, 15.0, 5.0)`` N m.
* ``"max"``: the largest torque each axis can produce alone, from the
  effectiveness matrix ``B = mixer.effectiveness_matrix(airframe)``: the sum of
  the positive entries of the axis' row (the rotors that push that way at full
  thrust, the others at zero). On the same quad-X it is ``(10.6, 10.6, 2.5)``
  N m. Use it when "1 means the most the frame can do" matters more than
  matching PX4's motor deltas.

Neither scale clips: like PX4's rate controller the normalized torque may
exceed 1 and the mixer (allocation with desaturation) decides what is flown.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mixer.airframe import Airframe
from mixer.effectiveness import effectiveness_matrix

Array = NDArray[np.float64]
TorqueScaling = Literal["px4", "max"]

# PX4 ControlAllocationPseudoInverse::normalizeControlAllocationMatrix zeroes
# mix entries below this and updateControlAllocationMatrixScale counts entries
# above it as "non-zero".
_PX4_MIX_EPS = 1e-3


def _finite(x: float, name: str) -> float:
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return v


def hover_thrust(airframe: Airframe) -> float:
    """Normalized collective thrust that holds the airframe's weight (PX4 ``MPC_THR_HOVER``).

    ``weight / max_total_thrust``, dimensionless in (0, 1) for a frame that can lift itself.
    """
    return airframe.weight / airframe.max_total_thrust


def thrust_to_newtons(normalized: float, airframe: Airframe) -> float:
    """Collective thrust (N, along body -z) of a PX4 normalized collective thrust in [0, 1].

    Linear in rotor thrust; values outside [0, 1] are mapped, not clipped.
    """
    return _finite(normalized, "normalized thrust") * airframe.max_total_thrust


def newtons_to_thrust(thrust_n: float, airframe: Airframe) -> float:
    """PX4 normalized collective thrust of a collective thrust ``thrust_n`` (N, along body -z)."""
    return _finite(thrust_n, "thrust (N)") / airframe.max_total_thrust


def torque_scale(airframe: Airframe, method: TorqueScaling = "px4") -> Array:
    """N m per unit of PX4 normalized torque, per body FRD axis, shape (3,).

    See the module docstring for ``"px4"`` (inverse of PX4's allocation scale)
    and ``"max"`` (largest torque of each axis alone, from the effectiveness matrix).
    """
    b = effectiveness_matrix(airframe)
    if method == "max":
        scale = np.clip(b[0:3, :], 0.0, None).sum(axis=1)
    elif method == "px4":
        # ControlAllocationPseudoInverse::updateControlAllocationMatrixScale
        # (with _normalize_rpy, the multicopter case).
        mix = np.linalg.pinv(b)  # (n, 6)
        s_rp = []
        for axis in (0, 1):
            col = mix[:, axis]
            n_nonzero = int(np.count_nonzero(np.abs(col) > _PX4_MIX_EPS))
            s_rp.append(math.sqrt(float(col @ col) / (n_nonzero / 2.0)) if n_nonzero else 1.0)
        s_yaw = float(np.max(mix[:, 2]))
        s = max(s_rp)
        scale = np.array((1.0 / s, 1.0 / s, 1.0 / s_yaw))
    else:
        raise ValueError(f"torque scaling must be 'px4' or 'max', got {method!r}")
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0.0):
        raise ValueError(f"airframe {airframe.name!r} gives no positive torque scale ({scale.tolist()})")
    return scale


def torque_to_newton_metres(normalized: ArrayLike, scale: ArrayLike) -> Array:
    """Body torque (N m, FRD, shape (3,)) of a normalized torque (3,) with ``scale`` from :func:`torque_scale`."""
    u = np.asarray(normalized, dtype=float).reshape(3)
    if not np.all(np.isfinite(u)):
        raise ValueError(f"normalized torque must be finite, got {u.tolist()}")
    return u * np.asarray(scale, dtype=float)


def newton_metres_to_torque(torque: ArrayLike, scale: ArrayLike) -> Array:
    """Normalized torque (3,) of a body torque (N m, FRD, shape (3,)); inverse of :func:`torque_to_newton_metres`."""
    tau = np.asarray(torque, dtype=float).reshape(3)
    if not np.all(np.isfinite(tau)):
        raise ValueError(f"torque (N m) must be finite, got {tau.tolist()}")
    return tau / np.asarray(scale, dtype=float)
