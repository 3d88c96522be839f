"""ZYX (yaw-pitch-roll) Euler angles, used by the classic Euler PID baseline.

``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, body FRD to world NED, as PX4's
``Eulerf``. Singular at pitch = +-pi/2 (gimbal lock): the reason the paper
prefers a geometric law.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def matrix_from_euler_zyx(roll: float, pitch: float, yaw: float) -> Array:
    """Rotation matrix (3, 3) from ZYX Euler angles (rad)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        (
            (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
            (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
            (-sp, cp * sr, cp * cr),
        )
    )


def euler_zyx_from_matrix(r: Array) -> Array:
    """``(roll, pitch, yaw)`` (rad) of a rotation matrix; pitch in [-pi/2, pi/2]."""
    pitch = -math.asin(max(-1.0, min(1.0, float(r[2, 0]))))
    roll = math.atan2(float(r[2, 1]), float(r[2, 2]))
    yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    return np.array((roll, pitch, yaw))


def wrap_angle(a: float) -> float:
    """Wrap an angle (rad) to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi
