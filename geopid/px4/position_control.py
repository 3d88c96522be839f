"""PX4 multicopter position controller: position P, velocity PID, acceleration to thrust and attitude.

Structure after PX4 ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``
(``PositionControl::update``, ``_positionControl``, ``_velocityControl``,
``_accelerationControl``, ``_inputValid``, ``updateHoverThrust``) and
``src/modules/mc_pos_control/PositionControl/ControlMath.cpp`` (``thrustToAttitude``,
``bodyzToAttitude``, ``limitTilt``, ``constrainXY``, ``addIfNotNanVector3f``).

Frames and units: world NED (m, m/s, m/s^2), yaw (rad) about world z from north
toward east, attitude quaternion ``(w, x, y, z)`` body FRD to world. Thrust is PX4's
*normalized* thrust: the thrust vector ``thrust_vector`` (3,) in world NED is the
collective thrust direction times its magnitude in [0, 1] of the vehicle's full
thrust; :mod:`geopid.px4.thrust_mapping` converts it to Newtons.

Set-points follow PX4's convention: a NaN component means "not controlled at this
level". Per axis at least one of position, velocity and acceleration must be set,
and x and y must come in pairs (``_inputValid``). The *state* (position, velocity)
must be finite; a non-finite state raises ValueError.

The loop:

1. ``v_sp = P_pos (p_sp - p) + v_ff``; the horizontal part is limited to
   ``MPC_XY_VEL_MAX`` with priority to the position term (``constrainXY``), the
   vertical part to ``[-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN]``.
2. ``a_sp = P_vel (v_sp - v) + I_state - D_vel dv/dt + a_ff`` (derivative on the
   measured acceleration).
3. Acceleration to thrust: body z is the unit vector of ``(-a_x, -a_y, g)`` tilted at
   most ``MPC_TILTMAX_AIR`` from vertical; the collective is
   ``(a_z * hover / g - hover) / cos(tilt)``, at least ``MPC_THR_MIN`` along body z.
   Hover thrust ``MPC_THR_HOVER`` is the normalized thrust that produces ``g``.
4. Saturation with vertical priority: the vertical thrust is capped so that
   ``min(|T_xy|, MPC_THR_XY_MARG)`` stays available horizontally, then the
   horizontal thrust is capped so ``|T| <= MPC_THR_MAX``.
5. Anti-windup: vertically the integral stops while the thrust is at its limit and
   the error pushes further; horizontally tracking anti-windup (Rundqwist 1990)
   with gain ``2 / P_vel,xy`` feeds back the acceleration that could not be produced.
   ``|I_z| <= g``.
6. Attitude from thrust direction and yaw (``bodyzToAttitude``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geopid.so3 import quat_from_matrix

Array = NDArray[np.float64]

# PX4 CONSTANTS_ONE_G (src/lib/geo/geo.h): PositionControl assumes hover thrust gives this.
CONSTANTS_ONE_G = 9.80665

# PX4 parameter defaults
# (src/modules/mc_pos_control/multicopter_position_control_gain_params.yaml,
#  multicopter_position_control_limits_params.yaml, multicopter_position_control_params.yaml).
MPC_XY_P = 0.95  # (m/s) / m
MPC_Z_P = 1.0  # (m/s) / m
MPC_XY_VEL_P_ACC = 1.8  # (m/s^2) / (m/s)
MPC_XY_VEL_I_ACC = 0.4  # (m/s^2) / m
MPC_XY_VEL_D_ACC = 0.2  # (m/s^2) / (m/s^2)
MPC_Z_VEL_P_ACC = 4.0
MPC_Z_VEL_I_ACC = 2.0
MPC_Z_VEL_D_ACC = 0.0
MPC_XY_VEL_MAX = 12.0  # m/s
MPC_Z_VEL_MAX_UP = 3.0  # m/s
MPC_Z_VEL_MAX_DN = 1.5  # m/s
MPC_TILTMAX_AIR = 45.0  # deg
MPC_THR_MIN = 0.12  # normalized
MPC_THR_MAX = 1.0  # normalized
MPC_THR_HOVER = 0.5  # normalized
MPC_THR_XY_MARG = 0.3  # normalized
MPC_VELD_LP = 5.0  # Hz, velocity-derivative low-pass (MulticopterPositionControl)

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class PositionControlParams:
    """PX4 ``mc_pos_control`` parameters; defaults are PX4's (names in the field docs).

    Attributes:
        pos_p: ``(MPC_XY_P, MPC_XY_P, MPC_Z_P)``, (m/s) per m.
        vel_p, vel_i, vel_d: ``MPC_XY_VEL_*_ACC`` (x, y) and ``MPC_Z_VEL_*_ACC`` (z).
        vel_max_xy, vel_max_up, vel_max_down: ``MPC_XY_VEL_MAX``, ``MPC_Z_VEL_MAX_UP``,
            ``MPC_Z_VEL_MAX_DN`` (m/s, magnitudes).
        tilt_max: ``MPC_TILTMAX_AIR`` in rad.
        thrust_min, thrust_max: ``MPC_THR_MIN``, ``MPC_THR_MAX`` (normalized).
        thrust_xy_margin: ``MPC_THR_XY_MARG`` (normalized).
        hover_thrust: ``MPC_THR_HOVER`` (normalized); for an airframe use
            ``thrust_mapping.hover_thrust(airframe)``.
        veld_lp_hz: ``MPC_VELD_LP``, cut-off of the velocity-derivative filter used
            when no acceleration measurement is given (0 disables the filter).
    """

    pos_p: tuple[float, float, float] = (MPC_XY_P, MPC_XY_P, MPC_Z_P)
    vel_p: tuple[float, float, float] = (MPC_XY_VEL_P_ACC, MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC)
    vel_i: tuple[float, float, float] = (MPC_XY_VEL_I_ACC, MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC)
    vel_d: tuple[float, float, float] = (MPC_XY_VEL_D_ACC, MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC)
    vel_max_xy: float = MPC_XY_VEL_MAX
    vel_max_up: float = MPC_Z_VEL_MAX_UP
    vel_max_down: float = MPC_Z_VEL_MAX_DN
    tilt_max: float = math.radians(MPC_TILTMAX_AIR)
    thrust_min: float = MPC_THR_MIN
    thrust_max: float = MPC_THR_MAX
    thrust_xy_margin: float = MPC_THR_XY_MARG
    hover_thrust: float = MPC_THR_HOVER
    veld_lp_hz: float = MPC_VELD_LP


@dataclass(frozen=True)
class PositionControlOutput:
    """One step's result; all vectors world NED.

    Attributes:
        q_d: attitude set-point (4,), ``(w, x, y, z)`` body FRD to world.
        thrust: normalized collective thrust in [0, 1] along body -z (PX4
            ``thrust_body[2] = -thrust``).
        thrust_vector: normalized thrust vector (3,); points along ``-body z`` of ``q_d``.
        acceleration_sp: acceleration set-point (3,), m/s^2, before saturation.
        velocity_sp: velocity set-point actually tracked (3,), m/s.
        yaw_sp: yaw set-point used (rad).
        yawspeed_sp: yaw-rate feed-forward (rad/s, about world z); 0 when none was given.
    """

    q_d: Array
    thrust: float
    thrust_vector: Array
    acceleration_sp: Array
    velocity_sp: Array
    yaw_sp: float
    yawspeed_sp: float


def _vector(x: ArrayLike, name: str, allow_nan: bool = False) -> Array:
    v = np.array(x, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"{name}: expected shape (3,), got {v.shape}")
    bad = np.isinf(v) if allow_nan else ~np.isfinite(v)
    if np.any(bad):
        what = "must not be infinite" if allow_nan else "must be finite"
        raise ValueError(f"{name}: {what}, got {v.tolist()}")
    return v


def _scalar(x: float, name: str, low: float | None = None, high: float | None = None) -> float:
    v = float(x)
    if not math.isfinite(v) or (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{name}: expected a finite value in [{low}, {high}], got {x!r}")
    return v


def add_if_not_nan(setpoint: Array, addition: Array) -> Array:
    """PX4 ``ControlMath::addIfNotNanVector3f``, elementwise, as a new array.

    Both finite: the sum. ``setpoint`` NaN: ``addition`` (NaN or not). ``addition``
    NaN: ``setpoint`` unchanged. So a NaN only survives where neither is set.
    """
    out = setpoint.copy()
    both = np.isfinite(setpoint) & np.isfinite(addition)
    out[both] = setpoint[both] + addition[both]
    sp_nan = ~np.isfinite(setpoint)
    out[sp_nan] = addition[sp_nan]
    return out


def constrain_xy(v0: Array, v1: Array, max_norm: float) -> Array:
    """PX4 ``ControlMath::constrainXY``: ``v0 + v1`` (2,) limited to ``max_norm``, ``v0`` first.

    If ``v0`` alone exceeds the limit it is scaled down and ``v1`` dropped; otherwise
    as much of ``v1`` is kept (along its own direction) as fits.
    """
    s = v0 + v1
    if not np.all(np.isfinite(s)) or math.hypot(*s) <= max_norm:
        # NaN (an uncontrolled velocity) passes through, as in PX4.
        return s
    n0 = math.hypot(*v0)
    if n0 >= max_norm:
        return v0 / n0 * max_norm
    if math.hypot(*(v1 - v0)) < 0.001:
        return v0 / n0 * max_norm
    if n0 < 0.001:
        return v1 / math.hypot(*v1) * max_norm
    # Solve |v0 + s u1| = max for s > 0 (u1 the unit of v1): s = -m + sqrt(m^2 - c).
    u1 = v1 / math.hypot(*v1)
    m = float(u1 @ v0)
    c = float(v0 @ v0) - max_norm * max_norm
    return v0 + u1 * (-m + math.sqrt(m * m - c))


def limit_tilt(body_unit: Array, world_unit: Array, max_angle: float) -> Array:
    """PX4 ``ControlMath::limitTilt``: rotate unit ``body_unit`` toward ``world_unit``
    (in their common plane) until the angle between them is at most ``max_angle`` (rad)."""
    dot = float(body_unit @ world_unit)
    ang = min(math.acos(min(max(dot, -1.0), 1.0)), max_angle)
    rejection = body_unit - dot * world_unit
    if float(rejection @ rejection) < 1e-12:
        # Exactly parallel: any orthogonal direction will do; PX4 uses x.
        rejection = np.array((1.0, 0.0, 0.0))
    return math.cos(ang) * world_unit + math.sin(ang) * rejection / math.sqrt(float(rejection @ rejection))


def body_z_to_attitude(body_z: ArrayLike, yaw_sp: float) -> Array:
    """PX4 ``ControlMath::bodyzToAttitude``: attitude (4,) with body z along ``body_z`` (world NED)
    and heading ``yaw_sp`` (rad). ``body_z`` need not be unit; a zero vector gives level.

    Body x is the horizontal heading direction made orthogonal to body z
    (``y_C x body_z`` with ``y_C = (-sin yaw, cos yaw, 0)``), flipped when inverted so
    the nose stays to the front.
    """
    z = np.array(body_z, dtype=float)
    if float(z @ z) < 1e-12:
        z = np.array((0.0, 0.0, 1.0))
    z = z / math.sqrt(float(z @ z))
    y_c = np.array((-math.sin(yaw_sp), math.cos(yaw_sp), 0.0))
    x = np.cross(y_c, z)
    if z[2] < 0.0:
        x = -x
    if abs(z[2]) < 1e-6:
        # Thrust horizontal: heading undefined; PX4 points body x down.
        x = np.array((0.0, 0.0, 1.0))
    x = x / math.sqrt(float(x @ x))
    y = np.cross(z, x)
    return quat_from_matrix(np.column_stack((x, y, z)))


def thrust_to_attitude(thrust_vector: ArrayLike, yaw_sp: float) -> tuple[Array, float]:
    """PX4 ``ControlMath::thrustToAttitude`` (default mode): ``(q_d (4,), |thrust|)``.

    Thrust acts along body -z, so body z is ``-thrust_vector``.
    """
    t = np.asarray(thrust_vector, dtype=float)
    return body_z_to_attitude(-t, yaw_sp), float(math.sqrt(float(t @ t)))


class PositionControl:
    """PX4 ``PositionControl`` cascade from position/velocity set-points to attitude and thrust.

    State: the velocity integral ``(3,)`` (m/s^2) and, when no acceleration
    measurement is passed, the velocity-derivative filter. Example::

        pc = PositionControl(PositionControlParams(hover_thrust=hover_thrust(airframe)))
        out = pc.update(position, velocity, dt=0.01, position_sp=(0, 0, -2), yaw_sp=0.0)
        out.q_d, out.thrust
    """

    def __init__(self, params: PositionControlParams | None = None, gravity: float = CONSTANTS_ONE_G) -> None:
        p = params if params is not None else PositionControlParams()
        self._g = _scalar(gravity, "gravity (m/s^2)", low=1e-3)
        self._gain_pos_p = np.zeros(3)
        self._gain_vel_p = np.zeros(3)
        self._gain_vel_i = np.zeros(3)
        self._gain_vel_d = np.zeros(3)
        self._lim_vel_xy = 0.0
        self._lim_vel_up = 0.0
        self._lim_vel_down = 0.0
        self._lim_tilt = 0.0
        self._lim_thr_min = 0.0
        self._lim_thr_max = 0.0
        self._lim_thr_xy_margin = 0.0
        self._hover_thrust = 0.5
        self._veld_lp_hz = 0.0
        self.set_position_gains(p.pos_p)
        self.set_velocity_gains(p.vel_p, p.vel_i, p.vel_d)
        self.set_velocity_limits(p.vel_max_xy, p.vel_max_up, p.vel_max_down)
        self.set_tilt_limit(p.tilt_max)
        self.set_thrust_limits(p.thrust_min, p.thrust_max)
        self.set_horizontal_thrust_margin(p.thrust_xy_margin)
        self.set_hover_thrust(p.hover_thrust)
        self.set_velocity_derivative_cutoff(p.veld_lp_hz)
        self._vel_int = np.zeros(3)
        self._acc_sp_prev = np.zeros(3)
        self._vel_prev: Array | None = None
        self._vel_dot = np.zeros(3)

    # -- setters (PX4 PositionControl::set*) -------------------------------------

    def set_position_gains(self, p: ArrayLike) -> None:
        """Position P gains (3,) ((m/s)/m), ``(MPC_XY_P, MPC_XY_P, MPC_Z_P)``."""
        g = _vector(p, "position P gain")
        if np.any(g < 0.0):
            raise ValueError("position gains must be >= 0")
        self._gain_pos_p = g

    def set_velocity_gains(self, p: ArrayLike, i: ArrayLike, d: ArrayLike) -> None:
        """Velocity PID gains, each (3,); P must be > 0 horizontally (it sets the anti-windup gain)."""
        gp, gi, gd = _vector(p, "velocity P"), _vector(i, "velocity I"), _vector(d, "velocity D")
        if np.any(gp < 0.0) or np.any(gi < 0.0) or np.any(gd < 0.0) or gp[0] <= 0.0:
            raise ValueError("velocity gains must be >= 0 and the horizontal P > 0")
        self._gain_vel_p, self._gain_vel_i, self._gain_vel_d = gp, gi, gd

    def set_velocity_limits(self, vel_horizontal: float, vel_up: float, vel_down: float) -> None:
        """Velocity limits (m/s, magnitudes >= 0): horizontal norm, climb, descent."""
        self._lim_vel_xy = _scalar(vel_horizontal, "horizontal velocity limit", low=0.0)
        self._lim_vel_up = _scalar(vel_up, "climb velocity limit", low=0.0)
        self._lim_vel_down = _scalar(vel_down, "descent velocity limit", low=0.0)

    def set_tilt_limit(self, tilt: float) -> None:
        """Maximum tilt of the thrust from vertical (rad, in [0, pi])."""
        self._lim_tilt = _scalar(tilt, "tilt limit (rad)", low=0.0, high=math.pi)

    def set_thrust_limits(self, minimum: float, maximum: float) -> None:
        """Normalized collective thrust limits; as PX4 the minimum is raised to 1e-3 so the
        thrust vector always has a direction to take the attitude from."""
        lo = _scalar(minimum, "minimum thrust", low=0.0, high=1.0)
        hi = _scalar(maximum, "maximum thrust", low=0.0, high=1.0)
        lo = max(lo, 10e-4)
        if hi < lo:
            raise ValueError(f"maximum thrust {hi} is below the minimum {lo}")
        self._lim_thr_min, self._lim_thr_max = lo, hi

    def set_horizontal_thrust_margin(self, margin: float) -> None:
        """Normalized thrust kept for horizontal control when vertical saturates (``MPC_THR_XY_MARG``)."""
        self._lim_thr_xy_margin = _scalar(margin, "horizontal thrust margin", low=0.0, high=1.0)

    def set_hover_thrust(self, hover: float) -> None:
        """Normalized hover thrust in (0, 1) (``MPC_THR_HOVER``); does not touch the integral."""
        self._hover_thrust = _scalar(hover, "hover thrust", low=1e-3, high=1.0)

    def update_hover_thrust(self, hover_new: float) -> None:
        """Change the hover thrust *and* shift the vertical integral so the output thrust
        does not jump (PX4 ``updateHoverThrust``, used with the hover-thrust estimator)."""
        h = _scalar(hover_new, "hover thrust", low=1e-3, high=1.0)
        # Same thrust before and after: a' = (a - g) h / h' + g; add a' - a to the integral.
        a = self._acc_sp_prev[2]
        self._vel_int[2] += (a - self._g) * self._hover_thrust / h + self._g - a
        self._hover_thrust = h

    def set_velocity_derivative_cutoff(self, hz: float) -> None:
        """Cut-off (Hz, >= 0; 0 = no filter) of the velocity derivative used for the D term."""
        self._veld_lp_hz = _scalar(hz, "velocity derivative cutoff (Hz)", low=0.0)

    def reset(self) -> None:
        """Zero the integral and forget the derivative filter (PX4 ``resetIntegral`` plus filter reset)."""
        self._vel_int = np.zeros(3)
        self._vel_prev = None
        self._vel_dot = np.zeros(3)
        self._acc_sp_prev = np.zeros(3)

    @property
    def integral(self) -> Array:
        """Velocity integral (3,), m/s^2, world NED."""
        return self._vel_int.copy()

    @property
    def hover_thrust(self) -> float:
        """Normalized hover thrust in [0.001, 1] (``MPC_THR_HOVER``)."""
        return self._hover_thrust

    # -- the law -----------------------------------------------------------------

    def update(
        self,
        position: ArrayLike,
        velocity: ArrayLike,
        dt: float,
        *,
        position_sp: ArrayLike = _NAN3,
        velocity_sp: ArrayLike = _NAN3,
        acceleration_sp: ArrayLike = _NAN3,
        yaw_sp: float = math.nan,
        yawspeed_sp: float = math.nan,
        yaw: float | None = None,
        acceleration: ArrayLike | None = None,
    ) -> PositionControlOutput:
        """One step of the cascade.

        Args:
            position: current position (3,), m, NED.
            velocity: current velocity (3,), m/s, NED.
            dt: step (s, > 0).
            position_sp, velocity_sp, acceleration_sp: set-points (3,), NED; NaN entries
                are not controlled; velocity and acceleration set-points add as feed-forward.
            yaw_sp: heading set-point (rad); NaN holds the current ``yaw``.
            yawspeed_sp: yaw-rate feed-forward (rad/s); NaN means 0.
            yaw: current heading (rad); required only when ``yaw_sp`` is NaN.
            acceleration: measured acceleration (3,), m/s^2, for the D term; when None
                the velocity is differentiated and low-passed at ``MPC_VELD_LP``.

        Raises:
            ValueError: non-finite state, missing set-points (PX4 ``_inputValid``), or bad dt.
        """
        pos = _vector(position, "position (m, NED)")
        vel = _vector(velocity, "velocity (m/s, NED)")
        h = _scalar(dt, "dt (s)")
        if h <= 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        pos_sp = _vector(position_sp, "position setpoint", allow_nan=True)
        vel_sp = _vector(velocity_sp, "velocity setpoint", allow_nan=True)
        acc_sp = _vector(acceleration_sp, "acceleration setpoint", allow_nan=True)
        self._check_setpoints(pos_sp, vel_sp, acc_sp)
        if math.isnan(float(yaw_sp)):
            if yaw is None:
                raise ValueError("yaw_sp is NaN (hold heading) but the current yaw was not given")
            yaw_sp = _scalar(yaw, "current yaw (rad)")
        else:
            yaw_sp = _scalar(yaw_sp, "yaw setpoint (rad)")
        yawspeed = float(yawspeed_sp)
        if math.isinf(yawspeed):
            raise ValueError(f"yawspeed setpoint must not be infinite, got {yawspeed_sp!r}")
        yawspeed = 0.0 if math.isnan(yawspeed) else yawspeed
        vel_dot = self._velocity_derivative(vel, h, acceleration)

        vel_sp = self._position_control(pos, pos_sp, vel_sp)
        acc_sp, thr_sp = self._velocity_control(vel, vel_dot, vel_sp, acc_sp, h)
        self._acc_sp_prev = acc_sp
        q_d, thrust = thrust_to_attitude(thr_sp, yaw_sp)
        return PositionControlOutput(
            q_d=q_d,
            thrust=thrust,
            thrust_vector=thr_sp,
            acceleration_sp=acc_sp,
            velocity_sp=vel_sp,
            yaw_sp=yaw_sp,
            yawspeed_sp=yawspeed,
        )

    @staticmethod
    def _check_setpoints(pos_sp: Array, vel_sp: Array, acc_sp: Array) -> None:
        # PositionControl::_inputValid (the state is finite by now).
        for i, axis in enumerate("xyz"):
            if not (math.isfinite(pos_sp[i]) or math.isfinite(vel_sp[i]) or math.isfinite(acc_sp[i])):
                raise ValueError(f"no position, velocity or acceleration setpoint on axis {axis}")
        for name, sp in (("position", pos_sp), ("velocity", vel_sp), ("acceleration", acc_sp)):
            if math.isfinite(sp[0]) != math.isfinite(sp[1]):
                raise ValueError(f"{name} setpoint: x and y must both be set or both be NaN, got {sp.tolist()}")

    def _velocity_derivative(self, vel: Array, dt: float, acceleration: ArrayLike | None) -> Array:
        if acceleration is not None:
            self._vel_prev = vel
            self._vel_dot = _vector(acceleration, "acceleration (m/s^2, NED)")
            return self._vel_dot
        if self._vel_prev is None:
            # First sample: no derivative yet (PX4 resets its filter to zero too).
            self._vel_dot = np.zeros(3)
        else:
            raw = (vel - self._vel_prev) / dt
            if self._veld_lp_hz > 0.0:
                # First-order low-pass, PX4 AlphaFilter with alpha = dt / (dt + tau).
                tau = 1.0 / (2.0 * math.pi * self._veld_lp_hz)
                alpha = dt / (dt + tau)
                self._vel_dot = self._vel_dot + alpha * (raw - self._vel_dot)
            else:
                self._vel_dot = raw
        self._vel_prev = vel
        return self._vel_dot

    def _position_control(self, pos: Array, pos_sp: Array, vel_ff: Array) -> Array:
        # PositionControl::_positionControl.
        vel_sp_position = (pos_sp - pos) * self._gain_pos_p
        vel_sp = add_if_not_nan(vel_ff, vel_sp_position)
        vel_sp_position = np.where(np.isfinite(vel_sp_position), vel_sp_position, 0.0)
        vel_sp[0:2] = constrain_xy(vel_sp_position[0:2], (vel_sp - vel_sp_position)[0:2], self._lim_vel_xy)
        if math.isfinite(vel_sp[2]):
            vel_sp[2] = min(max(vel_sp[2], -self._lim_vel_up), self._lim_vel_down)
        return vel_sp

    def _acceleration_control(self, acc_sp: Array) -> Array:
        # PositionControl::_accelerationControl: attitude from horizontal acceleration
        # assuming the vertical is exactly gravity, then the collective from the vertical.
        body_z = np.array((-acc_sp[0], -acc_sp[1], self._g))
        body_z = body_z / math.sqrt(float(body_z @ body_z))
        body_z = limit_tilt(body_z, np.array((0.0, 0.0, 1.0)), self._lim_tilt)
        collective = acc_sp[2] * (self._hover_thrust / self._g) - self._hover_thrust
        # Project onto the planned body z so the vertical component is what was asked.
        collective /= float(body_z[2])
        collective = min(collective, -self._lim_thr_min)
        return body_z * collective

    def _velocity_control(
        self, vel: Array, vel_dot: Array, vel_sp: Array, acc_ff: Array, dt: float
    ) -> tuple[Array, Array]:
        # PositionControl::_velocityControl.
        vel_error = vel_sp - vel
        acc_sp_velocity = vel_error * self._gain_vel_p + self._vel_int - vel_dot * self._gain_vel_d
        acc_sp = add_if_not_nan(acc_ff, acc_sp_velocity)
        thr_sp = self._acceleration_control(acc_sp)

        # Vertical anti-windup: stop integrating into a saturated thrust.
        if (thr_sp[2] >= -self._lim_thr_min and vel_error[2] >= 0.0) or (
            thr_sp[2] <= -self._lim_thr_max and vel_error[2] <= 0.0
        ):
            vel_error[2] = 0.0

        # Vertical priority with a horizontal margin.
        thr_xy = thr_sp[0:2].copy()
        thr_xy_norm = math.hypot(*thr_xy)
        thr_max_sq = self._lim_thr_max**2
        allocated_xy = min(thr_xy_norm, self._lim_thr_xy_margin)
        thr_z_max_sq = thr_max_sq - allocated_xy**2
        thr_sp[2] = max(thr_sp[2], -math.sqrt(max(thr_z_max_sq, 0.0)))
        thr_max_xy_sq = thr_max_sq - thr_sp[2] ** 2
        thr_max_xy = math.sqrt(thr_max_xy_sq) if thr_max_xy_sq > 0.0 else 0.0
        if thr_xy_norm > thr_max_xy:
            thr_sp[0:2] = thr_xy / thr_xy_norm * thr_max_xy

        # Horizontal tracking anti-windup (Rundqwist 1990): feed back the part of the
        # acceleration the saturated thrust cannot produce.
        acc_xy_produced = thr_sp[0:2] * (self._g / self._hover_thrust)
        arw_gain = 2.0 / self._gain_vel_p[0]
        acc_xy = acc_sp[0:2]
        saturated_xy = float(acc_xy @ acc_xy) > float(acc_xy_produced @ acc_xy_produced)
        acc_limited_xy = acc_xy_produced if saturated_xy else acc_xy
        vel_error[0:2] = vel_error[0:2] - arw_gain * (acc_xy - acc_limited_xy)

        vel_error = np.where(np.isfinite(vel_error), vel_error, 0.0)
        self._vel_int = self._vel_int + vel_error * self._gain_vel_i * dt
        self._vel_int[2] = math.copysign(min(abs(self._vel_int[2]), self._g), self._vel_int[2])
        return acc_sp, thr_sp
