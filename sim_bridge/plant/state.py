"""The vehicle state: an immutable value passed into and returned by the plant step.

Frames and units (ARCHITECTURE.md section 2): world NED, body FRD, ``R`` maps body
vectors to world vectors, SI units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# Tolerance on ||R^T R - I|| (max abs entry) accepted by the public
# constructor. Loose on purpose: it rejects "not a rotation" (a typo, Euler
# angles passed as a matrix), not the 1e-12 round-off of a long simulation.
_ORTHO_TOL = 1e-6


def _vector(value: ArrayLike, name: str, length: int) -> Array:
    """A read-only float copy of ``value`` with shape ``(length,)`` and finite entries."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"VehicleState.{name}: expected {length} numbers, got {value!r}") from None
    if arr.shape != (length,):
        raise ValueError(f"VehicleState.{name}: expected shape ({length},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"VehicleState.{name}: non-finite value(s) {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False, slots=True)
class VehicleState:
    """State of one multicopter at time ``t``.

    Attributes:
        t: simulated time (s).
        position: (3,) centre of mass in world NED (m); ``z >= 0`` is at or
            below the ground plane when the plant's ground model is on.
        velocity: (3,) velocity of the centre of mass in world NED (m/s).
        R: (3, 3) attitude, body FRD to world NED, in SO(3).
        omega: (3,) body angular velocity ``Omega`` in body FRD (rad/s).
        motors: (n,) delivered normalized rotor thrust ``t`` in [0, 1]
            (thrust of rotor i is ``ct_i * t_i``); PX4 rotor order.

    The public constructor copies the arrays, makes them read-only and checks
    shapes, finiteness and that ``R`` is a rotation (to 1e-6); it raises
    ``ValueError`` otherwise. The plant builds its results through the
    unchecked ``_from_floats``, after checking them for finiteness itself.
    """

    t: float
    position: Array
    velocity: Array
    R: Array
    omega: Array
    motors: Array

    def __post_init__(self) -> None:
        t = float(self.t)
        if not math.isfinite(t):
            raise ValueError(f"VehicleState.t: must be finite, got {self.t!r}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position", _vector(self.position, "position", 3))
        object.__setattr__(self, "velocity", _vector(self.velocity, "velocity", 3))
        object.__setattr__(self, "omega", _vector(self.omega, "omega", 3))
        try:
            r = np.array(self.R, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"VehicleState.R: expected a 3x3 matrix, got {self.R!r}") from None
        if r.shape != (3, 3):
            raise ValueError(f"VehicleState.R: expected shape (3, 3), got {r.shape}")
        if not np.all(np.isfinite(r)):
            raise ValueError(f"VehicleState.R: non-finite value(s) {r.tolist()}")
        ortho = float(np.max(np.abs(r.T @ r - np.eye(3))))
        if ortho > _ORTHO_TOL or np.linalg.det(r) <= 0.0:
            raise ValueError(
                f"VehicleState.R: not a rotation matrix (||R^T R - I||_max = {ortho:.3g}, det = {np.linalg.det(r):.3g})"
            )
        r.setflags(write=False)
        object.__setattr__(self, "R", r)
        n = np.shape(self.motors)
        if len(n) != 1 or n[0] < 1:
            raise ValueError(f"VehicleState.motors: expected shape (n,) with n >= 1, got {n}")
        motors = _vector(self.motors, "motors", n[0])
        if np.any(motors < 0.0) or np.any(motors > 1.0):
            raise ValueError(f"VehicleState.motors: normalized thrust must be in [0, 1], got {motors.tolist()}")
        object.__setattr__(self, "motors", motors)

    @property
    def n_rotors(self) -> int:
        """Number of rotors (length of ``motors``)."""
        return int(self.motors.shape[0])

    @classmethod
    def _from_floats(cls, t: float, pos_vel_r_omega: Sequence[float], motors: Sequence[float]) -> VehicleState:
        """Unchecked fast constructor used by the plant's hot path.

        ``pos_vel_r_omega`` is 18 floats: position (3), velocity (3), R row-major
        (9), omega (3). One read-only buffer holds every field; the arrays are
        views into it (one allocation instead of six: about 1.5 us saved).
        """
        buf = np.array((*pos_vel_r_omega, *motors))
        buf.setflags(write=False)
        self = object.__new__(cls)
        setattr_ = object.__setattr__
        setattr_(self, "t", t)
        setattr_(self, "position", buf[0:3])
        setattr_(self, "velocity", buf[3:6])
        setattr_(self, "R", buf[6:15].reshape(3, 3))
        setattr_(self, "omega", buf[15:18])
        setattr_(self, "motors", buf[18:])
        return self

    def __repr__(self) -> str:
        return (
            f"VehicleState(t={self.t!r}, position={self.position.tolist()}, velocity={self.velocity.tolist()}, "
            f"R={self.R.tolist()}, omega={self.omega.tolist()}, motors={self.motors.tolist()})"
        )
