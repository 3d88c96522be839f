"""The vehicle state the controllers see, and how it is assembled from telemetry.

Frames and units (ARCHITECTURE.md section 2): world NED, body FRD, ``R`` body to
world, quaternion ``(w, x, y, z)``, SI units. Times: ``t`` is the vehicle's
clock (s; simulated time in lockstep), ``received`` the companion's
``time.monotonic()`` (s) when the message arrived.

Two sources, as PX4 offers them:

* ``ODOMETRY`` (331) alone: pose, twist, body rates in one message
  (PX4 ``src/modules/mavlink/streams/ODOMETRY.hpp``; its ``child_frame_id``
  follows the velocity frame of ``vehicle_odometry``, ``MAV_FRAME_LOCAL_NED``
  from EKF2, while our vehicle sends ``MAV_FRAME_BODY_FRD``: both are handled,
  see :func:`companion.link.decode_odometry`).
* ``ATTITUDE_QUATERNION`` (31) + ``LOCAL_POSITION_NED`` (32): combined by
  :class:`AttitudePositionFuser` when no ODOMETRY stream exists.

This module has no MAVLink in it: the link decodes messages into these types.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from geopid.so3 import matrix_from_quat, quat_normalize

Array = NDArray[np.float64]


class KinematicState(Protocol):
    """What the control step reads of a state (``companion.control_stack.ControlStack.step``).

    ``position`` (3,) m and ``velocity`` (3,) m/s in world NED, ``R`` (3, 3) body FRD to
    world NED, ``omega`` (3,) rad/s in body FRD. :class:`StateEstimate` is one; the
    in-process loop (``geopid.lab.offline``) passes the plant's state or a measured copy.
    """

    @property
    def position(self) -> Array: ...

    @property
    def velocity(self) -> Array: ...

    @property
    def R(self) -> Array: ...

    @property
    def omega(self) -> Array: ...


@dataclass(frozen=True, slots=True)
class StateEstimate:
    """One full state sample.

    Attributes:
        t: vehicle time of the sample (s).
        position: (3,) m, world NED.
        velocity: (3,) m/s, world NED.
        q: (4,) unit quaternion (w, x, y, z), body FRD to world NED.
        R: (3, 3) the same rotation as a matrix.
        omega: (3,) body angular velocity (rad/s), body FRD.
        received: companion monotonic time of arrival (s).
        source: ``"odometry"`` or ``"attitude+position"``.
    """

    t: float
    position: Array
    velocity: Array
    q: Array
    R: Array
    omega: Array
    received: float
    source: str = "odometry"

    @property
    def t_usec(self) -> int:
        """Vehicle time in whole microseconds (the lockstep stamp)."""
        return int(round(self.t * 1e6))

    def is_finite(self) -> bool:
        """True when every component is finite."""
        isf = math.isfinite
        try:  # on plain floats: the hot path (once per control tick)
            xs = self.position.tolist() + self.velocity.tolist() + self.q.tolist() + self.omega.tolist()
            # A sum of finite floats is finite unless it overflows; NaN or inf anywhere makes it
            # NaN or inf. So a finite sum settles it, and only a non-finite one needs the per-element look.
            if isf(sum(xs)):
                return True
            return all(isf(x) for x in xs)
        except TypeError:  # not a flat float array
            return bool(
                np.all(np.isfinite(self.position))
                and np.all(np.isfinite(self.velocity))
                and np.all(np.isfinite(self.q))
                and np.all(np.isfinite(self.omega))
            )

    @property
    def yaw(self) -> float:
        """Heading (rad), ZYX yaw of ``R``."""
        return math.atan2(float(self.R[1, 0]), float(self.R[0, 0]))


def make_state(
    t: float, position: Array, velocity: Array, q: Array, omega: Array, received: float, source: str = "odometry"
) -> StateEstimate:
    """Build a :class:`StateEstimate`, normalising ``q`` and computing ``R``."""
    qn = quat_normalize(np.asarray(q, dtype=float))
    return StateEstimate(
        t=float(t),
        position=np.asarray(position, dtype=float),
        velocity=np.asarray(velocity, dtype=float),
        q=qn,
        R=matrix_from_quat(qn),
        omega=np.asarray(omega, dtype=float),
        received=float(received),
        source=source,
    )


class AttitudePositionFuser:
    """Combine ``ATTITUDE_QUATERNION`` and ``LOCAL_POSITION_NED`` into :class:`StateEstimate`.

    A state is produced on each attitude sample once a position sample no older
    than ``max_skew`` (s, vehicle time) exists: the attitude stream is the faster
    one on PX4 and carries the body rates the attitude loop needs most.
    """

    def __init__(self, max_skew: float = 0.1) -> None:
        self.max_skew = float(max_skew)
        self._pos: tuple[float, Array, Array] | None = None

    def position(self, t: float, position: Array, velocity: Array) -> None:
        """A ``LOCAL_POSITION_NED`` sample: time (s), position (m) and velocity (m/s), NED."""
        self._pos = (float(t), np.asarray(position, dtype=float), np.asarray(velocity, dtype=float))

    def attitude(self, t: float, q: Array, omega: Array, received: float) -> StateEstimate | None:
        """An ``ATTITUDE_QUATERNION`` sample; returns the fused state, or None without a recent position."""
        if self._pos is None:
            return None
        tp, p, v = self._pos
        if abs(float(t) - tp) > self.max_skew:
            return None
        return make_state(t, p, v, q, omega, received, source="attitude+position")
