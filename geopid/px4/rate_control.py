"""PX4 multicopter body-rate PID with integrator anti-windup; output is normalized torque.

Structure after PX4 ``src/lib/rate_control/rate_control.cpp`` (``RateControl::update``,
``RateControl::updateIntegral``, ``RateControl::setSaturationStatus``), with the
gains composed as ``src/modules/mc_rate_control/MulticopterRateControl.cpp``
(``parameters_updated``) does: the ideal-form gain ``MC_*RATE_K`` multiplies
P, I and D (not the feed-forward).

Per axis, with ``e = rate_sp - rate``::

    u = P e + I_state - D angular_accel + FF rate_sp

* The derivative acts on the *measurement* (the body angular acceleration), not on
  the error, so a step in the set-point gives no derivative kick.
* ``u`` is computed with the integral of the previous step, then the integral is
  advanced (first order): ``I_state += i_factor * I e dt``, clamped to
  ``+-MC_*R_INT_LIM``; ``i_factor = max(0, 1 - (e / 400 deg/s)^2)`` weakens the
  integration for very large rate errors (flips) as PX4 does.
* Anti-windup by allocator feedback: when the allocator reports an axis saturated
  positive (it could not deliver more positive torque) the error fed to the
  integral is limited to <= 0, and to >= 0 when saturated negative, so the
  integral only ever moves out of saturation.
* The integral is not advanced while ``landed``.

Units: rates rad/s and angular acceleration rad/s^2 about body FRD axes; the output
is PX4's normalized torque, nominally in [-1, 1] but not clipped here (the
allocator desaturates). ``geopid.px4.thrust_mapping`` converts it to N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geopid.px4._checks import finite_vector, time_step

Array = NDArray[np.float64]

# PX4 parameter defaults (src/modules/mc_rate_control/mc_rate_control_params.yaml).
MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P = 0.15, 0.15, 0.2  # per rad/s
MC_ROLLRATE_I, MC_PITCHRATE_I, MC_YAWRATE_I = 0.2, 0.2, 0.1  # per rad
MC_ROLLRATE_D, MC_PITCHRATE_D, MC_YAWRATE_D = 0.003, 0.003, 0.0  # per rad/s^2
MC_ROLLRATE_FF, MC_PITCHRATE_FF, MC_YAWRATE_FF = 0.0, 0.0, 0.0  # per rad/s
MC_ROLLRATE_K, MC_PITCHRATE_K, MC_YAWRATE_K = 1.0, 1.0, 1.0
MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM = 0.3, 0.3, 0.3  # normalized torque

# RateControl::updateIntegral: rate error at which i_factor reaches 0.
_I_FACTOR_RATE = math.radians(400.0)


def _flags(x: ArrayLike, name: str) -> NDArray[np.bool_]:
    v = np.asarray(x)
    if v.shape != (3,):
        raise ValueError(f"{name}: expected 3 flags, got shape {v.shape}")
    return v.astype(bool)


@dataclass(frozen=True)
class RateGains:
    """PX4 ``mc_rate_control`` parameters per body axis ``(roll, pitch, yaw)``; defaults are PX4's.

    Attributes:
        p: ``MC_*RATE_P``, normalized torque per rad/s.
        i: ``MC_*RATE_I``, normalized torque per rad.
        d: ``MC_*RATE_D``, normalized torque per rad/s^2.
        ff: ``MC_*RATE_FF``, normalized torque per rad/s of set-point.
        k: ``MC_*RATE_K``, ideal-form gain multiplying p, i and d.
        integrator_limit: ``MC_RR_INT_LIM``, ``MC_PR_INT_LIM``, ``MC_YR_INT_LIM``.
    """

    p: tuple[float, float, float] = (MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P)
    i: tuple[float, float, float] = (MC_ROLLRATE_I, MC_PITCHRATE_I, MC_YAWRATE_I)
    d: tuple[float, float, float] = (MC_ROLLRATE_D, MC_PITCHRATE_D, MC_YAWRATE_D)
    ff: tuple[float, float, float] = (MC_ROLLRATE_FF, MC_PITCHRATE_FF, MC_YAWRATE_FF)
    k: tuple[float, float, float] = (MC_ROLLRATE_K, MC_PITCHRATE_K, MC_YAWRATE_K)
    integrator_limit: tuple[float, float, float] = (MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM)


class RateControl:
    """Three-axis body-rate PID (PX4 ``RateControl``). State: the integral (3,) and saturation flags.

    Example::

        rc = RateControl()
        rc.set_saturation_status(positive=[False] * 3, negative=[False] * 3)
        u = rc.update(rate, rate_sp, angular_accel, dt=0.004)   # normalized torque (3,)
    """

    def __init__(self, gains: RateGains | None = None) -> None:
        g = gains if gains is not None else RateGains()
        self._gain_p = np.zeros(3)
        self._gain_i = np.zeros(3)
        self._gain_d = np.zeros(3)
        self._gain_ff = np.zeros(3)
        self._lim_int = np.zeros(3)
        self._rate_int = np.zeros(3)
        self._sat_pos = np.zeros(3, dtype=bool)
        self._sat_neg = np.zeros(3, dtype=bool)
        k = finite_vector(g.k, "rate gain K")
        # MulticopterRateControl::parameters_updated: K scales P, I and D.
        self.set_gains(
            k * finite_vector(g.p, "rate P"), k * finite_vector(g.i, "rate I"), k * finite_vector(g.d, "rate D")
        )
        self.set_feed_forward_gain(g.ff)
        self.set_integrator_limit(g.integrator_limit)

    # -- setters (PX4 RateControl::setGains, setIntegratorLimit, setFeedForwardGain) --

    def set_gains(self, p: ArrayLike, i: ArrayLike, d: ArrayLike) -> None:
        """Set parallel-form P (per rad/s), I (per rad) and D (per rad/s^2) gains, each (3,), >= 0."""
        gp, gi, gd = finite_vector(p, "rate P"), finite_vector(i, "rate I"), finite_vector(d, "rate D")
        if np.any(gp < 0.0) or np.any(gi < 0.0) or np.any(gd < 0.0):
            raise ValueError("rate P, I and D gains must be >= 0")
        self._gain_p, self._gain_i, self._gain_d = gp.copy(), gi.copy(), gd.copy()

    def set_integrator_limit(self, limit: ArrayLike) -> None:
        """Set the integral's absolute limit per axis (normalized torque, >= 0)."""
        lim = finite_vector(limit, "integrator limit")
        if np.any(lim < 0.0):
            raise ValueError(f"integrator limits must be >= 0, got {lim.tolist()}")
        self._lim_int = lim.copy()
        self._rate_int = np.clip(self._rate_int, -lim, lim)

    def set_feed_forward_gain(self, ff: ArrayLike) -> None:
        """Set the rate-set-point feed-forward gain per axis (normalized torque per rad/s)."""
        self._gain_ff = finite_vector(ff, "rate feed-forward gain").copy()

    def set_saturation_status(self, positive: ArrayLike, negative: ArrayLike) -> None:
        """Record which axes the allocator could not serve, per direction (3 flags each).

        PX4 ``MulticopterRateControl`` sets ``positive[i]`` when the allocator's
        unallocated torque on axis ``i`` is > 0 (more positive torque was asked
        than delivered) and ``negative[i]`` when it is < 0. The flags hold until set again.
        """
        self._sat_pos = _flags(positive, "positive saturation")
        self._sat_neg = _flags(negative, "negative saturation")

    def set_saturation_from_unallocated(self, unallocated_torque: ArrayLike, eps: float = 1e-6) -> None:
        """Saturation flags from the allocator's unallocated torque (3,), as PX4 derives them."""
        u = finite_vector(unallocated_torque, "unallocated torque")
        self.set_saturation_status(u > eps, u < -eps)

    def reset_integral(self) -> None:
        """Zero the integral (PX4 does this while disarmed)."""
        self._rate_int = np.zeros(3)

    @property
    def integral(self) -> Array:
        """Integral term (3,), normalized torque."""
        return self._rate_int.copy()

    @property
    def gains(self) -> tuple[Array, Array, Array, Array]:
        """Effective ``(P, I, D, FF)`` gains, each (3,), after the K scaling."""
        return self._gain_p.copy(), self._gain_i.copy(), self._gain_d.copy(), self._gain_ff.copy()

    # -- the law -----------------------------------------------------------------

    def update(
        self,
        rate: ArrayLike,
        rate_sp: ArrayLike,
        angular_accel: ArrayLike,
        dt: float,
        landed: bool = False,
    ) -> Array:
        """One control step; returns normalized torque (3,), body FRD.

        Args:
            rate: measured body rates (3,), rad/s.
            rate_sp: body-rate set-point (3,), rad/s.
            angular_accel: measured (filtered) body angular acceleration (3,), rad/s^2,
                the derivative term's input.
            dt: time since the previous step (s, > 0).
            landed: when true the integral is held (PX4: landed or maybe-landed).
        """
        w = finite_vector(rate, "rate (rad/s)")
        w_sp = finite_vector(rate_sp, "rate setpoint (rad/s)")
        acc = finite_vector(angular_accel, "angular acceleration (rad/s^2)")
        h = time_step(dt)
        error = w_sp - w
        torque = self._gain_p * error + self._rate_int - self._gain_d * acc + self._gain_ff * w_sp
        if not landed:
            self._update_integral(error, h)
        return torque

    def _update_integral(self, error: Array, dt: float) -> None:
        # RateControl::updateIntegral.
        e = error.copy()
        # Only let the integral move away from a saturated direction.
        e = np.where(self._sat_pos, np.minimum(e, 0.0), e)
        e = np.where(self._sat_neg, np.maximum(e, 0.0), e)
        # Weaken integration for very large errors (bounce-back after flips).
        i_factor = np.maximum(0.0, 1.0 - (e / _I_FACTOR_RATE) ** 2)
        rate_i = self._rate_int + i_factor * self._gain_i * e * dt
        self._rate_int = np.clip(rate_i, -self._lim_int, self._lim_int)
