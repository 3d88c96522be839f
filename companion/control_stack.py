"""One control step of the companion: state + reference sample in, set-point out.

Pure computation (no sockets, no clocks, no logging): the loop drivers in
:mod:`companion.loop` call :meth:`ControlStack.step` once per tick and send
what it returns.

Per mode (:mod:`companion.outputs`):

* ``motors``: ``PositionController`` (thrust ``f`` and ``R_d``) -> attitude
  reference (``Omega_d``, ``dOmega_d`` as the scenario's ``reference.omega_d`` asks:
  the paper's finite difference at the control period, or differential
  flatness) -> the scenario's attitude law (``make_attitude_controller``, the
  geometric PID) -> ``mixer.allocation.Allocator`` (torque and thrust limited to
  what the rotors deliver; its ``saturated`` flag goes back to the attitude law's
  anti-windup on the next step) -> rotor commands ``u``.
* ``attitude``: position loop and attitude reference as above; the set-point is
  ``(q(R_d), Omega_d, f normalized)``.
* ``rates``: position loop and attitude reference; ``GeometricRateLaw`` turns the
  attitude error into body rates; the set-point is ``(rates, f normalized)``.

The errors of ARCHITECTURE.md section 8 are computed here for every mode, against the
companion's own ``R_d`` and ``Omega_d``: ``Q = R_d^T R``, ``omega = Omega - Q^T Omega_d``,
position error ``b - b_d``. The torque ``tau`` is known only in motors mode (it is
the allocator's delivered torque); in the attitude modes it is computed onboard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.control.attitude import make_attitude_controller
from companion.control.attitude.geometric_pid import GeometricPID
from companion.control.attitude_reference import (
    AnalyticAttitudeReference,
    AttitudeReference,
    FiniteDifferenceAttitudeReference,
)
from companion.control.position import PositionController
from companion.control.reference import ReferenceSample
from companion.outputs import (
    AttitudeSetpoint,
    GeometricRateLaw,
    MotorSetpoint,
    OutputMode,
    Setpoint,
    ThrustMapping,
)
from companion.state_estimate import StateEstimate
from geopid.scenario import Scenario
from geopid.so3 import quat_from_matrix
from mixer.airframe import Airframe
from mixer.allocation import Allocator

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """What one control step produced.

    Attributes:
        setpoint: what to send (:class:`MotorSetpoint` or :class:`AttitudeSetpoint`).
        thrust_n: collective thrust demand (N, along body -z) after limits.
        torque: (3,) torque the rotors deliver (N m, body FRD), motors mode; else None.
        torque_demand: (3,) the attitude law's demand before allocation (N m), motors mode; else None.
        R_d: (3, 3) desired attitude; Omega_d: (3,) desired rate (rad/s, desired body frame).
        attitude_error: angle of ``Q = R_d^T R`` (rad).
        omega_error: (3,) ``Omega - Q^T Omega_d`` (rad/s, body FRD).
        position_error: (3,) ``b - b_d`` (m, NED).
        position_d: (3,) ``b_d`` (m, NED).
        saturated: an allocator, thrust or rate limit acted on this step.
        integrator: (3,) the attitude law's integrator state (motors mode), else None.
    """

    setpoint: Setpoint
    thrust_n: float
    torque: Array | None
    torque_demand: Array | None
    R_d: Array
    Omega_d: Array
    attitude_error: float
    omega_error: Array
    position_error: Array
    position_d: Array
    saturated: bool
    integrator: Array | None = None


def _angle_of(Q: Array) -> float:
    c = 0.5 * (float(Q[0, 0] + Q[1, 1] + Q[2, 2]) - 1.0)
    return math.acos(max(-1.0, min(1.0, c)))


def _integrator_of(law: object) -> Array | None:
    """The integrator state the attitude law used for its latest torque (its diagnostics' ``integrator``)."""
    fast = getattr(type(law), "integrator_used", None)
    if fast is not None:
        return law.integrator_used  # type: ignore[attr-defined]
    diag = law.last  # type: ignore[attr-defined]
    return None if diag is None else np.asarray(diag.integrator, dtype=float)


class ControlStack:
    """The companion's controllers for one output mode (see module docstring).

    Args:
        scenario: the validated scenario (gains, attitude law, ``reference.omega_d``, airmode).
        airframe: the airframe (mass, inertia, rotors).
        mode: the output mode.
        dt: control period (s): the finite-difference step of ``Omega_d`` and the
            integration step of the attitude law.
        hover_thrust: the vehicle's normalized hover thrust; None derives it from the airframe.
        rate_law: the rates-mode law (default :class:`GeometricRateLaw` with PX4's gains).
    """

    def __init__(
        self,
        scenario: Scenario,
        airframe: Airframe,
        mode: OutputMode,
        dt: float,
        hover_thrust: float | None = None,
        rate_law: GeometricRateLaw | None = None,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"control period dt (s): must be > 0, got {dt!r}")
        self.mode = OutputMode(mode)
        self.dt = float(dt)
        self.airframe = airframe
        ctl = scenario.control
        self.position = PositionController.from_config(ctl.position_gains, airframe.mass, airframe.gravity)
        self.omega_d_method = scenario.reference.omega_d
        if self.omega_d_method == "analytic":
            pg = ctl.position_gains
            self._analytic = AnalyticAttitudeReference(airframe.mass, airframe.gravity, pg.P, pg.L_v, mode="feedback")
        self._fd = FiniteDifferenceAttitudeReference(self.dt)
        self.attitude = make_attitude_controller(ctl, airframe) if self.mode is OutputMode.MOTORS else None
        self.allocator = Allocator(airframe, airmode=ctl.airmode) if self.mode is OutputMode.MOTORS else None
        self.thrust_map = ThrustMapping(airframe, hover_thrust)
        self.rate_law = rate_law or GeometricRateLaw()
        self._saturated = False
        self._idle_motors = np.zeros(airframe.n_rotors)
        # Motors mode with the geometric PID: the fused float path (:meth:`_step_motors`),
        # the same arithmetic as the modules' public calls without their per-call arrays.
        self._fast = self.mode is OutputMode.MOTORS and type(self.attitude) is GeometricPID

    def reset_reference(self) -> None:
        """Forget the ``Omega_d`` finite-difference history (next step: ``Omega_d = 0``)."""
        self._fd.reset()

    def reset(self) -> None:
        """Forget all controller state (integrator, ``Omega_d`` history, anti-windup flag)."""
        self._fd.reset()
        if self.attitude is not None:
            self.attitude.reset()
        self._saturated = False

    def _attitude_reference(self, state: StateEstimate, ref: ReferenceSample, pos: object) -> AttitudeReference:
        if self.omega_d_method == "analytic":
            ar = self._analytic.update(
                ref,
                A=pos.A,
                R=state.R,
                omega=state.omega,  # type: ignore[attr-defined]
                velocity=state.velocity,
                thrust=pos.thrust,
            )  # type: ignore[attr-defined]
            return AttitudeReference(pos.R_d, ar.Omega_d, ar.dOmega_d)  # type: ignore[attr-defined]
        return self._fd.update(pos.R_d)  # type: ignore[attr-defined]

    def step(self, state: StateEstimate, ref: ReferenceSample, dt: float | None = None) -> ControlOutput:
        """One control step for ``state`` against the reference sample ``ref``.

        ``dt`` (s): the time since the previous step's state (default: the nominal period);
        it is the finite-difference step of ``Omega_d`` and the integration step of the
        attitude law (real time steps on each new state sample, whose spacing the vehicle sets).
        """
        h = self.dt if dt is None else float(dt)
        self._fd.h = h
        if self._fast:
            return self._step_motors(state, ref, h)
        pos = self.position.update(state.position, state.velocity, state.R, ref)
        att_ref = self._attitude_reference(state, ref, pos)
        R, R_d, Om_d = state.R, att_ref.R_d, att_ref.Omega_d
        Q = R_d.T @ R
        omega_err = state.omega - Q.T @ Om_d
        saturated = pos.saturated.any
        torque = None
        tau_demand = None
        integrator = None
        if self.mode is OutputMode.MOTORS:
            assert self.attitude is not None and self.allocator is not None
            tau = self.attitude.update(R, state.omega, att_ref, h, saturated=self._saturated)
            res = self.allocator.allocate(tau, pos.thrust)
            self._saturated = bool(res.saturated)
            saturated = saturated or res.saturated
            torque = np.asarray(res.torque, dtype=float)
            tau_demand = np.asarray(tau, dtype=float)
            integrator = _integrator_of(self.attitude)
            sp: Setpoint = MotorSetpoint(np.asarray(res.commands, dtype=float))
            thrust_n = float(res.thrust)
        else:
            thrust, clipped = self.thrust_map.normalize(pos.thrust)
            saturated = saturated or clipped
            thrust_n = self.thrust_map.newtons(thrust)
            if self.mode is OutputMode.ATTITUDE:
                sp = AttitudeSetpoint(quat_from_matrix(R_d), np.asarray(Om_d, dtype=float), thrust)
            else:
                rates, limited = self.rate_law.update(R, R_d, Om_d)
                saturated = saturated or limited
                sp = AttitudeSetpoint(np.array((1.0, 0.0, 0.0, 0.0)), rates, thrust, rates_only=True)
        return ControlOutput(
            setpoint=sp,
            thrust_n=thrust_n,
            torque=torque,
            torque_demand=tau_demand,
            R_d=R_d,
            Omega_d=np.asarray(Om_d, dtype=float),
            attitude_error=_angle_of(Q),
            omega_error=omega_err,
            position_error=state.position - ref.position,
            position_d=np.asarray(ref.position, dtype=float),
            saturated=bool(saturated),
            integrator=integrator,
        )

    def _step_motors(self, state: StateEstimate, ref: ReferenceSample, h: float) -> ControlOutput:
        """:meth:`step` in motors mode with the geometric PID, on floats (the hot path).

        The same calls as the generic path in their float forms
        (``PositionController.solve``, ``FiniteDifferenceAttitudeReference.update_floats``,
        ``GeometricPID.update_floats``, ``Allocator.allocate_fast``): the set-point, thrust,
        torques, ``R_d``, ``Omega_d`` and integrator are bit-identical to it. The errors reuse
        the PID's ``Q = R_d^T R`` and ``omega`` (its plain-float products; the generic path's
        numpy products may differ from them in the last bit).
        """
        R = state.R
        rl = R.tolist()
        f, rows, _a_lim, A, tilted, low, high = self.position.solve(
            state.position.tolist(), state.velocity.tolist(), rl, ref
        )
        R_d = np.array(rows)
        if self.omega_d_method == "analytic":
            ar = self._analytic.update(ref, A=np.array(A), R=R, omega=state.omega, velocity=state.velocity, thrust=f)
            Om_d = ar.Omega_d
            om, dom = Om_d.tolist(), ar.dOmega_d.tolist()
        else:
            om, dom = self._fd.update_floats(R_d)
            Om_d = np.array(om)
        law: GeometricPID = self.attitude  # type: ignore[assignment]
        out = law.update_floats(rl, state.omega.tolist(), rows, om, dom, h, self._saturated)
        t0, t1, t2 = out[0], out[1], out[2]
        u, torque, thrust_n, alloc_sat = self.allocator.allocate_fast(t0, t1, t2, f)  # type: ignore[union-attr]
        self._saturated = alloc_sat
        c = 0.5 * (out[6] + out[10] + out[14] - 1.0)  # angle of Q, as _angle_of
        return ControlOutput(
            setpoint=MotorSetpoint(u),
            thrust_n=thrust_n,
            torque=torque,
            torque_demand=np.array((t0, t1, t2)),
            R_d=R_d,
            Omega_d=Om_d,
            attitude_error=math.acos(max(-1.0, min(1.0, c))),
            omega_error=np.array(out[15:18]),
            position_error=state.position - ref.position,
            position_d=np.asarray(ref.position, dtype=float),
            saturated=bool(tilted or low or high or alloc_sat),
            integrator=law.integrator_used,
        )

    def idle(self, state: StateEstimate | None) -> Setpoint:
        """A harmless set-point for the ground and the handshake: motors off / zero thrust.

        Attitude mode holds the current heading level; rates mode asks for zero rates.
        PX4 needs a set-point stream before it accepts OFFBOARD (and ignores its
        outputs while disarmed).
        """
        if self.mode is OutputMode.MOTORS:
            return MotorSetpoint(self._idle_motors.copy())
        if self.mode is OutputMode.ATTITUDE:
            yaw = 0.0 if state is None else state.yaw
            q = np.array((math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)))
            return AttitudeSetpoint(q, np.zeros(3), 0.0)
        return AttitudeSetpoint(np.array((1.0, 0.0, 0.0, 0.0)), np.zeros(3), 0.0, rates_only=True)
