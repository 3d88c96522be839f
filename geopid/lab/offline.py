"""In-process closed loop: plant + ``ControlStack``, no MAVLink.

This is the flight the paper study, the benchmarks and the tests fly. The control
step is the companion's own, ``companion.control_stack.ControlStack.step`` (the one
place it is composed), in the output mode of ``plant.actuation``: ``"wrench"`` (thrust
and torque demand applied directly) or ``"motors"`` (through the allocator).
``geopid.lab`` may import both ``companion`` and ``sim_bridge``; they never import
each other.

One flight (:func:`run_flight`), at physics step ``h = plant.physics_dt`` and
control period ``n h`` (``n`` = ``Scenario.control_steps`` physics steps per tick):

1. every control tick ``k`` (time ``t_k``): the measured state (the true state
   plus optional white noise from the seed) and the reference sample at ``t_k``
   -> ``ControlStack.step`` (position loop, attitude reference, attitude law, and
   with ``"motors"`` the allocator, whose ``saturated`` flag goes to the law's next
   update: anti-windup);
2. the set-point is held (zero-order hold) over the ``n`` physics steps
   (``Quadrotor.step_wrench(f, tau)`` or ``Quadrotor.step(commands)``).

Every physics step is recorded (state at ``t_k`` and the command held over
``[t_k, t_k + h)``); the attitude error is the angle of ``Q = R_d^T R`` (paper
(3), ``geopid.so3.angle_batch``) and the rate error ``|omega|``,
``omega = Omega - Q^T Omega_d`` (paper (4)), both against the latest control tick's
reference.

The loop never raises for a flight that goes wrong: on a non-finite value, a
position error above :data:`DIVERGED_POSITION_M`, a body rate above
:data:`DIVERGED_RATE`, or (with the ground on) touching the ground while the
reference is above it, it stops early and marks the result ``diverged``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.control.reference import Reference, make_reference
from companion.control_stack import ControlOutput, ControlStack
from companion.metrics import METRIC_KEYS, steady_state_metrics
from companion.outputs import MotorSetpoint, OutputMode, WrenchSetpoint
from geopid.scenario import Scenario, ScenarioError, load_scenario
from geopid.so3 import angle_batch, exp, matrix_from_euler_zyx
from mixer import Airframe
from mixer.airframe import resolve_airframe
from sim_bridge.plant import Quadrotor, SinusoidDisturbance, VehicleState

Array = NDArray[np.float64]

DIVERGED_POSITION_M = 100.0  # m from the reference: the flight is lost
DIVERGED_RATE = 100.0  # rad/s body rate: the flight is lost
DIVERGED_ATTITUDE_DEG = 90.0  # attitude error at the end above this: diverged (ARCHITECTURE.md section 8)


@dataclass
class FlightResult:
    """Time series of one flight, one row per physics step (SI; world NED, body FRD).

    Attributes:
        t: (N,) s. position, velocity: (N, 3) m, m/s (world). R: (N, 3, 3) body to world.
        omega: (N, 3) body rate Omega (rad/s, body).
        position_d, velocity_d: (N, 3) the reference at the latest control tick.
        yaw_d: (N,) rad. R_d: (N, 3, 3). Omega_d, dOmega_d: (N, 3) desired body frame.
        att_err_deg: (N,) angle of Q = R_d^T R (deg). omega_err: (N,) |Omega - Q^T Omega_d| (rad/s).
        omega_err_vec: (N, 3) the vector omega of paper (4) (rad/s, body).
        torque: (N, 3) the attitude law's demand (N m, body). torque_delivered: (N, 3)
            what reached the body (the allocator's result with "motors", = torque with "wrench").
        thrust: (N,) commanded collective thrust (N). thrust_delivered: (N,).
        F_I: (N, 3) the attitude law's integrator state after the tick (``F_I`` of the
            geometric PID, ``integral`` of the others; NaN if it has none).
        motor_commands: (N, n) rotor commands u in [0, 1] ("motors"; NaN with "wrench").
        saturated: (N,) bool: allocator saturation ("motors") at the tick.
        position_saturated: (N,) bool: the position loop's tilt or thrust limit acted.
        diverged: the loop stopped early (``reason`` says why).
        duration: planned flight time (s). wall_time: s of wall clock for the loop.
    """

    scenario: str
    controller: str
    actuation: str
    physics_dt: float
    control_dt: float
    duration: float
    t: Array
    position: Array
    velocity: Array
    R: Array
    omega: Array
    position_d: Array
    velocity_d: Array
    yaw_d: Array
    R_d: Array
    Omega_d: Array
    dOmega_d: Array
    att_err_deg: Array
    omega_err: Array
    omega_err_vec: Array
    torque: Array
    torque_delivered: Array
    thrust: Array
    thrust_delivered: Array
    F_I: Array
    motor_commands: Array
    saturated: Array
    position_saturated: Array
    diverged: bool = False
    reason: str = ""
    wall_time: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of recorded physics steps."""
        return int(self.t.shape[0])

    @property
    def pos_err(self) -> Array:
        """(N,) |b - b_d| (m)."""
        return np.linalg.norm(self.position - self.position_d, axis=1)


# --------------------------------------------------------------------------
# Building the pieces
# --------------------------------------------------------------------------


def scenario_airframe(sc: Scenario) -> Airframe:
    """The airframe of ``plant.airframe``: a bundled name or a path to a TOML file."""
    return resolve_airframe(sc.plant.airframe)


def make_disturbance(sc: Scenario) -> SinusoidDisturbance | None:
    """The plant's disturbance torque of ``[disturbance]`` (``None`` for kind "none")."""
    d = sc.disturbance
    if d.kind == "none":
        return None
    return SinusoidDisturbance(d.constant, d.amplitude, d.omega, d.phase)


def initial_state(sc: Scenario, quad: Quadrotor, ref: Reference, rng: np.random.Generator) -> VehicleState:
    """ARCHITECTURE.md section 8: at rest, level, ``initial.offset`` from ``b_d(0)``, heading ``psi_d(0)``.

    Plus the optional ``initial`` velocity, yaw and attitude offsets, body rate and
    random offsets (std ``position_std`` m, ``attitude_std_deg`` deg, from the seed).
    """
    ini = sc.initial
    s0 = ref.sample(0.0)
    pos = s0.position + np.asarray(ini.offset)
    if ini.position_std > 0.0:
        pos = pos + rng.normal(0.0, ini.position_std, 3)
    R = matrix_from_euler_zyx(0.0, 0.0, s0.yaw + ini.yaw_offset) @ exp(np.asarray(ini.attitude_offset, dtype=float))
    if ini.attitude_std_deg > 0.0:
        R = R @ exp(rng.normal(0.0, math.radians(ini.attitude_std_deg), 3))
    return quad.initial_state(pos, velocity=ini.velocity, omega=ini.omega, R=R)


@dataclass
class Components:
    """The parts of one offline flight (built by :func:`build`)."""

    scenario: Scenario
    airframe: Airframe
    quad: Quadrotor
    reference: Reference
    stack: ControlStack

    @property
    def controller(self) -> Any:
        """The attitude law the stack flies."""
        return self.stack.attitude


#: ``plant.actuation`` -> the control stack's output mode.
ACTUATION_MODES = {"wrench": OutputMode.WRENCH, "motors": OutputMode.MOTORS}


def build(sc: Scenario, controller: Any = None) -> Components:
    """Plant, reference and control stack (``plant.actuation``'s output mode) of ``sc``.

    Args:
        controller: an attitude law object with ``update(R, Omega, ref, dt, saturated)``
            (any that follows the interface); ``None`` builds ``control.attitude``.

    Raises:
        ScenarioError: ``control.attitude`` is not a registered law.
        ValueError: a value the components refuse (the message names it).
    """
    af = scenario_airframe(sc)
    quad = Quadrotor(
        af,
        integrator=sc.plant.integrator,
        motor_time_constant=sc.plant.motor_time_constant,
        disturbance=make_disturbance(sc),
        ground=sc.plant.ground,
    )
    ref = make_reference(sc.reference)
    ctrl_dt = sc.control_steps * sc.plant.physics_dt
    stack = ControlStack(sc, af, ACTUATION_MODES[sc.plant.actuation], ctrl_dt, attitude=controller)
    return Components(sc, af, quad, ref, stack)


# --------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Measured:
    """The measured state the control step sees (the true state plus noise)."""

    position: Array
    velocity: Array
    R: Array
    omega: Array


def _integrator_state(ctrl: Any) -> Any:
    for name in ("F_I", "integral"):
        v = getattr(ctrl, name, None)
        if v is not None:
            return v
    return None


def run_flight(
    sc: Scenario | str | Path,
    controller: Any = None,
    *,
    seed: int | None = None,
    duration: float | None = None,
    overrides: Sequence[str] = (),
) -> FlightResult:
    """Fly one scenario in-process and record it (module docstring).

    Args:
        sc: a :class:`scenario.Scenario`, or a bundled name / path to load (with ``overrides``).
        controller: an attitude law following the interface (default: ``control.attitude``).
            It is ``reset()`` first if it has a ``reset``.
        seed: random seed for noise and random initial offsets (default ``sc.seed``).
            The flight is deterministic for a seed.
        duration: override of ``sc.duration`` (s).

    Returns:
        :class:`FlightResult`; ``diverged`` marks a flight stopped early.

    Raises:
        ScenarioError / ValueError: a bad scenario or component value (never for a
        flight that diverges).
    """
    if not isinstance(sc, Scenario):
        sc = load_scenario(sc, overrides)
    elif overrides:
        raise ValueError("run_flight: overrides apply only when the scenario is given by name or path")
    comp = build(sc, controller)
    quad, ref, stack = comp.quad, comp.reference, comp.stack
    ctrl = stack.attitude
    stack.reset()
    rng = np.random.default_rng(sc.seed if seed is None else seed)
    h = sc.plant.physics_dt
    n_sub = sc.control_steps
    ctrl_dt = stack.dt
    T = sc.duration if duration is None else float(duration)
    n_steps = int(round(T / h))
    n_rot = quad.n_rotors
    state = initial_state(sc, quad, ref, rng)
    noise = sc.noise
    noisy = noise.position_std > 0 or noise.velocity_std > 0 or noise.attitude_std_deg > 0 or noise.omega_std > 0
    att_std = math.radians(noise.attitude_std_deg)
    motors = stack.mode is OutputMode.MOTORS
    ground = sc.plant.ground

    # records
    t_ = np.empty(n_steps)
    pos_ = np.empty((n_steps, 3))
    vel_ = np.empty((n_steps, 3))
    R_ = np.empty((n_steps, 3, 3))
    om_ = np.empty((n_steps, 3))
    pd_ = np.empty((n_steps, 3))
    vd_ = np.empty((n_steps, 3))
    yd_ = np.empty(n_steps)
    Rd_ = np.empty((n_steps, 3, 3))
    Od_ = np.empty((n_steps, 3))
    dOd_ = np.empty((n_steps, 3))
    tau_ = np.empty((n_steps, 3))
    taud_ = np.empty((n_steps, 3))
    f_ = np.empty(n_steps)
    fd_ = np.empty(n_steps)
    FI_ = np.full((n_steps, 3), np.nan)
    u_ = np.full((n_steps, n_rot), np.nan)
    sat_ = np.zeros(n_steps, dtype=bool)
    psat_ = np.zeros(n_steps, dtype=bool)

    diverged, reason = False, ""
    cmds: Array = np.empty(0)  # the held set-point: rotor commands ("motors") or (f, tau) ("wrench")
    f_held, tau_held = 0.0, np.zeros(3)
    out: ControlOutput | None = None
    s = None
    fi = None
    k = 0
    wall0 = time.perf_counter()
    try:
        while k < n_steps:
            t = k * h
            if k % n_sub == 0:
                # ---- control tick
                s = ref.sample(t)
                measured: Any = state
                if noisy:
                    measured = _Measured(
                        state.position + rng.normal(0.0, noise.position_std, 3),
                        state.velocity + rng.normal(0.0, noise.velocity_std, 3),
                        state.R @ exp(rng.normal(0.0, att_std, 3)),
                        state.omega + rng.normal(0.0, noise.omega_std, 3),
                    )
                out = stack.step(measured, s)
                sp = out.setpoint
                if isinstance(sp, MotorSetpoint):
                    cmds = sp.commands
                elif isinstance(sp, WrenchSetpoint):
                    f_held, tau_held = sp.thrust, sp.torque
                fi = _integrator_state(ctrl)
            assert out is not None and s is not None
            # ---- record the state at t_k and the command held over the step
            t_[k] = t
            pos_[k] = state.position
            vel_[k] = state.velocity
            R_[k] = state.R
            om_[k] = state.omega
            pd_[k] = s.position
            vd_[k] = s.velocity
            yd_[k] = s.yaw
            Rd_[k] = out.R_d
            Od_[k] = out.Omega_d
            dOd_[k] = out.dOmega_d
            tau_[k] = out.torque_demand
            taud_[k] = out.torque
            f_[k] = out.thrust_demand
            fd_[k] = out.thrust_n
            if fi is not None:
                FI_[k] = fi
            if motors:
                u_[k] = cmds
            sat_[k] = out.actuator_saturated
            psat_[k] = out.position_saturated
            # ---- physics
            if motors:
                state = quad.step(state, cmds, h)
            else:
                state = quad.step_wrench(state, f_held, tau_held, h)
            k += 1
            # ---- lost?
            pe = state.position - s.position
            w = state.omega
            if float(pe @ pe) > DIVERGED_POSITION_M**2:
                diverged, reason = True, f"position error above {DIVERGED_POSITION_M} m at t = {k * h:.2f} s"
                break
            if float(w @ w) > DIVERGED_RATE**2:
                diverged, reason = True, f"body rate above {DIVERGED_RATE} rad/s at t = {k * h:.2f} s"
                break
            if ground and state.position[2] >= 0.0 and s.position[2] < -0.1:
                diverged, reason = True, f"hit the ground at t = {k * h:.2f} s"
                break
    except (ValueError, FloatingPointError, OverflowError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
        diverged, reason = True, f"numerical failure at t = {k * h:.2f} s: {exc}"
    wall = time.perf_counter() - wall0

    n = k
    R_, Rd_, Od_ = R_[:n], Rd_[:n], Od_[:n]
    Q = np.einsum("nji,njk->nik", Rd_, R_)  # Q = R_d^T R (paper (3))
    ang = np.degrees(angle_batch(Q))
    w_err = om_[:n] - np.einsum("nji,nj->ni", Q, Od_)  # omega = Omega - Q^T Omega_d (paper (4))
    name = getattr(ctrl, "name", type(ctrl).__name__)
    return FlightResult(
        scenario=sc.name,
        controller=str(name),
        actuation=sc.plant.actuation,
        physics_dt=h,
        control_dt=ctrl_dt,
        duration=T,
        t=t_[:n],
        position=pos_[:n],
        velocity=vel_[:n],
        R=R_,
        omega=om_[:n],
        position_d=pd_[:n],
        velocity_d=vd_[:n],
        yaw_d=yd_[:n],
        R_d=Rd_,
        Omega_d=Od_,
        dOmega_d=dOd_[:n],
        att_err_deg=ang,
        omega_err=np.linalg.norm(w_err, axis=1),
        omega_err_vec=w_err,
        torque=tau_[:n],
        torque_delivered=taud_[:n],
        thrust=f_[:n],
        thrust_delivered=fd_[:n],
        F_I=FI_[:n],
        motor_commands=u_[:n],
        saturated=sat_[:n],
        position_saturated=psat_[:n],
        diverged=diverged,
        reason=reason,
        wall_time=wall,
    )


# --------------------------------------------------------------------------
# Metrics (ARCHITECTURE.md section 8)
# --------------------------------------------------------------------------


def compute_metrics(result: FlightResult, window: float = 10.0) -> dict[str, Any]:
    """ARCHITECTURE.md section 8 steady-state metrics over the last ``window`` s of the planned flight.

    Keys: ``att_rms_deg``, ``att_max_deg`` (angle of Q, deg), ``omega_rms`` (RMS of
    |omega|, rad/s), ``pos_rms_m`` (RMS of |b - b_d|, m), ``tau_mean``, ``tau_max``
    (|tau| of the attitude law's demand, N m), ``diverged`` (bool: stopped early,
    a NaN, or an attitude error above 90 deg at the end). A flight stopped early
    has no samples in the window when it stopped before it: those values are NaN.
    The definitions are ``companion.metrics.steady_state_metrics``, shared with
    the SITL flight so that the two compare like for like.
    """
    m = steady_state_metrics(
        result.t,
        np.radians(result.att_err_deg),
        result.omega_err,
        result.pos_err,
        np.linalg.norm(result.torque, axis=1),
        window,
        t_end=result.duration - result.control_dt,
    )
    vals = m.as_dict()
    vals["diverged"] = bool(result.diverged or m.diverged or result.n == 0)
    return vals


def fly(
    name_or_path: str | Path = "paper-helix",
    overrides: Sequence[str] = (),
    controller: Any = None,
    seed: int | None = None,
) -> tuple[FlightResult, dict[str, Any]]:
    """Load, fly and measure a scenario: ``(result, metrics)``."""
    sc = load_scenario(name_or_path, overrides)
    res = run_flight(sc, controller, seed=seed)
    return res, compute_metrics(res, sc.metrics_window)


__all__ = [
    "ACTUATION_MODES",
    "METRIC_KEYS",
    "Components",
    "FlightResult",
    "ScenarioError",
    "build",
    "compute_metrics",
    "fly",
    "initial_state",
    "make_disturbance",
    "run_flight",
    "scenario_airframe",
]
