"""PX4 multicopter attitude controller: quaternion P law to a body-rate set-point.

Structure after PX4 ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``
(``AttitudeControl::setProportionalGain``, ``AttitudeControl::update``), the
form PX4 flies with ``MC_REF_FF = 0`` (its default: the reference model
off, the commanded yaw rate fed forward at unity):

1. *Reduced attitude*: the shortest rotation taking the current thrust axis
   (body z in world) onto the desired one, applied to the current attitude. This is
   the attitude that corrects tilt only, so roll and pitch are served first.
2. *Yaw weight* ``MC_YAW_WEIGHT``: the remaining rotation about the desired body z
   (the "delta yaw") is scaled by the weight before it is recombined, so a large
   heading error does not steal authority from tilt. The yaw P gain is divided by
   the weight so that for small errors the yaw loop gain is still ``MC_YAW_P``.
3. Error ``e = 2 sign(w) * imag(q^-1 q_d)``, i.e. ``2 sin(angle/2)`` times the
   error axis in the body frame; ``rate_sp = P * e`` (per axis).
4. Feed-forward: a yaw rate about the *world* z axis (PX4
   ``yawspeed_setpoint``), expressed in the body frame as ``R^T e3 * yawspeed``;
   optionally a full body-rate feed-forward (see :meth:`AttitudeControl.update`).
5. Per-axis rate limits ``MC_ROLLRATE_MAX``, ``MC_PITCHRATE_MAX``, ``MC_YAWRATE_MAX``.

Frames and units: world NED, body FRD, quaternions ``(w, x, y, z)`` rotating
body to world (``so3.matrix_from_quat``), rates in rad/s about body FRD axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geopid.px4._checks import finite_vector
from geopid.so3 import quat_conjugate, quat_multiply

Array = NDArray[np.float64]

# PX4 parameter defaults (src/modules/mc_att_control/mc_att_control_params.yaml).
MC_ROLL_P = 4.0  # (rad/s) / rad
MC_PITCH_P = 4.0  # (rad/s) / rad
MC_YAW_P = 2.8  # (rad/s) / rad
MC_YAW_WEIGHT = 0.4  # [0, 1]
MC_ROLLRATE_MAX = 220.0  # deg/s
MC_PITCHRATE_MAX = 220.0  # deg/s
MC_YAWRATE_MAX = 200.0  # deg/s


def _unit_quat(q: ArrayLike, name: str) -> Array:
    v = finite_vector(q, name, 4)
    n = math.sqrt(float(v @ v))
    if n < 1e-9:
        raise ValueError(f"{name}: zero quaternion")
    return v / n


def _cross(a: Array, b: Array) -> Array:
    # Written out: np.cross costs ~10 us per call on (3,) arrays.
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


def quat_canonical(q: Array) -> Array:
    """``q`` or ``-q``, whichever has its first non-negligible component positive.

    The same rotation; PX4 ``Quaternion::canonical`` picks this representative so
    that the error quaternion describes the short way round (angle <= pi).
    """
    for c in q:
        if abs(c) > 1e-7:
            return q if c > 0.0 else -q
    return q


def quat_from_two_vectors(src: Array, dst: Array) -> Array:
    """Shortest rotation ``(w, x, y, z)`` taking direction ``src`` to ``dst`` (both (3,)).

    The "half-way" construction of PX4's ``Quaternion(src, dst)`` (matrix library):
    ``w = src.dst + |src||dst|``, ``xyz = src x dst``, normalised. When the vectors
    are opposite the axis is any vector orthogonal to ``src``; as PX4, it is
    ``src`` crossed with the coordinate axis along which ``src`` is smallest.
    """
    cr = _cross(src, dst)
    dt = float(src @ dst)
    if float(cr @ cr) < 1e-10 and dt < 0.0:
        a = np.abs(src)
        if a[0] < a[1]:
            e = np.array((1.0, 0.0, 0.0)) if a[0] < a[2] else np.array((0.0, 0.0, 1.0))
        else:
            e = np.array((0.0, 1.0, 0.0)) if a[1] < a[2] else np.array((0.0, 0.0, 1.0))
        q = np.concatenate(((0.0,), _cross(src, e)))
    else:
        q = np.concatenate(((dt + math.sqrt(float(src @ src) * float(dst @ dst)),), cr))
    return q / math.sqrt(float(q @ q))


def _dcm_z(q: Array) -> Array:
    """Third column of the rotation matrix of ``q``: body z expressed in world."""
    w, x, y, z = q
    return np.array((2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z))


def _world_z_in_body(q: Array) -> Array:
    """World z (down) expressed in body axes: the third row of ``R(q)``, i.e. ``R^T e3``."""
    w, x, y, z = q
    return np.array((2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z))


@dataclass(frozen=True)
class AttitudeGains:
    """PX4 ``mc_att_control`` parameters (defaults are PX4's).

    Attributes:
        p: ``(MC_ROLL_P, MC_PITCH_P, MC_YAW_P)``, (rad/s) per rad of error.
        yaw_weight: ``MC_YAW_WEIGHT`` in [0, 1].
        rate_max: ``(MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX)`` in rad/s
            (PX4 stores deg/s; converted here).
    """

    p: tuple[float, float, float] = (MC_ROLL_P, MC_PITCH_P, MC_YAW_P)
    yaw_weight: float = MC_YAW_WEIGHT
    rate_max: tuple[float, float, float] = (
        math.radians(MC_ROLLRATE_MAX),
        math.radians(MC_PITCHRATE_MAX),
        math.radians(MC_YAWRATE_MAX),
    )


class AttitudeControl:
    """Quaternion attitude P controller (PX4 ``AttitudeControl``); stateless apart from gains.

    Example::

        ctl = AttitudeControl()
        rate_sp = ctl.update(q, q_d, yawspeed_setpoint=0.3)   # rad/s, body FRD
    """

    def __init__(self, gains: AttitudeGains | None = None) -> None:
        g = gains if gains is not None else AttitudeGains()
        self._p = np.zeros(3)
        self._yaw_w = 1.0
        self._rate_limit = np.zeros(3)
        self.set_proportional_gain(g.p, g.yaw_weight)
        self.set_rate_limit(g.rate_max)

    def set_proportional_gain(self, p: ArrayLike, yaw_weight: float) -> None:
        """Set ``(roll, pitch, yaw)`` P gains ((rad/s)/rad) and the yaw weight (clamped to [0, 1]).

        As PX4 ``setProportionalGain``: the yaw gain is divided by the weight so
        that the small-error yaw loop gain stays ``p[2]`` whatever the weight.
        """
        gain = finite_vector(p, "attitude P gain").copy()
        if np.any(gain < 0.0):
            raise ValueError(f"attitude P gains must be >= 0, got {gain.tolist()}")
        w = float(yaw_weight)
        if not math.isfinite(w):
            raise ValueError(f"yaw weight must be finite, got {yaw_weight!r}")
        self._yaw_w = min(max(w, 0.0), 1.0)
        if self._yaw_w > 1e-4:
            gain[2] /= self._yaw_w
        self._p = gain

    def set_rate_limit(self, rate_limit: ArrayLike) -> None:
        """Set per-axis body-rate limits (rad/s, > 0), PX4 ``MC_*RATE_MAX``."""
        lim = finite_vector(rate_limit, "rate limit (rad/s)")
        if np.any(lim <= 0.0):
            raise ValueError(f"rate limits must be > 0 rad/s, got {lim.tolist()}")
        self._rate_limit = lim.copy()

    @property
    def proportional_gain(self) -> Array:
        """Effective P gains (3,) after the yaw-weight compensation."""
        return self._p.copy()

    @property
    def yaw_weight(self) -> float:
        """``MC_YAW_WEIGHT`` as clamped to [0, 1]."""
        return self._yaw_w

    @property
    def rate_limit(self) -> Array:
        """Per-axis body-rate limits (3,), rad/s, body FRD."""
        return self._rate_limit.copy()

    def update(
        self,
        q: ArrayLike,
        q_d: ArrayLike,
        yawspeed_setpoint: float | None = None,
        body_rate_feedforward: ArrayLike | None = None,
    ) -> Array:
        """Body-rate set-point (rad/s, FRD, shape (3,)) driving attitude ``q`` toward ``q_d``.

        Args:
            q: current attitude (4,), ``(w, x, y, z)`` body FRD to world NED.
            q_d: desired attitude (4,), same convention; normalised here.
            yawspeed_setpoint: feed-forward rate (rad/s) about the *world* z axis (NED
                down, so positive turns the nose east from north), PX4's
                ``yawspeed_setpoint``; ``None`` for none.
            body_rate_feedforward: optional extra feed-forward (3,) already in the
                current body frame (rad/s), added before the rate limit. PX4 has no
                such input in its default configuration; the cascade baseline uses it
                to feed the reference's full angular velocity when asked to.

        Raises:
            ValueError: on a non-finite or wrongly shaped input.
        """
        q = _unit_quat(q, "attitude q")
        qd = _unit_quat(q_d, "attitude setpoint q_d")

        # (1) Reduced attitude: AttitudeControl::update, "qd_red(e_z, e_z_d)".
        e_z = _dcm_z(q)
        e_z_d = _dcm_z(qd)
        qd_red = quat_from_two_vectors(e_z, e_z_d)
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            # Thrust axes opposite: PX4 falls back to full attitude control, which
            # needs no yaw input in that corner case.
            qd_red = qd
        else:
            # The tilt rotation is expressed in world, so it multiplies from the left.
            qd_red = quat_multiply(qd_red, q)

        # (2) Delta yaw qd = qd_red * qd_dyaw; scale its angle by the yaw weight.
        qd_dyaw = quat_canonical(quat_multiply(quat_conjugate(qd_red), qd))
        cw = min(max(float(qd_dyaw[0]), -1.0), 1.0)
        sz = min(max(float(qd_dyaw[3]), -1.0), 1.0)
        qd = quat_multiply(
            qd_red,
            np.array((math.cos(self._yaw_w * math.acos(cw)), 0.0, 0.0, math.sin(self._yaw_w * math.asin(sz)))),
        )

        # (3) Error quaternion from q to qd, in body axes; 2 sin(angle/2) * axis.
        qe = quat_canonical(quat_multiply(quat_conjugate(q), qd))
        rate_sp = 2.0 * qe[1:4] * self._p

        # (4) Yaw-rate feed-forward about world z, mapped into body axes (legacy
        # AttitudeControl::update: q.inversed().dcm_z() * yawspeed_setpoint).
        if yawspeed_setpoint is not None:
            r = float(yawspeed_setpoint)
            if not math.isfinite(r):
                raise ValueError(f"yawspeed setpoint must be finite or None, got {yawspeed_setpoint!r}")
            rate_sp = rate_sp + _world_z_in_body(q) * r
        if body_rate_feedforward is not None:
            rate_sp = rate_sp + finite_vector(body_rate_feedforward, "body-rate feed-forward (rad/s)")

        # (5) Rate limits.
        return np.clip(rate_sp, -self._rate_limit, self._rate_limit)
