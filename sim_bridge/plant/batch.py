"""N multicopters stepped together, vectorised with numpy: the same model as :mod:`sim_bridge.plant.quadrotor`.

For studies and benchmarks that fly many vehicles (gain sweeps, Monte Carlo
over initial conditions). Every vehicle shares the airframe, the step ``h``
and the time ``t``; each has its own state and inputs. The arithmetic is the
single-vehicle plant's, written with component arrays of length N (no
per-vehicle Python loop, no batched 3x3 ``matmul``), so both plants agree to
round-off (tested to 1e-12 over 100 steps, ground contacts included).

Shapes: N vehicles, n rotors. Frames and units as the single plant (world
NED, body FRD, ``R`` body to world, SI).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geopid.so3.euler import matrix_from_euler_zyx
from mixer.airframe import Airframe
from mixer.thrust_curve import command_to_thrust
from sim_bridge.plant.disturbance import DisturbanceLike, SinusoidDisturbance
from sim_bridge.plant.quadrotor import Quadrotor, check_step, lag_factors
from sim_bridge.plant.rotation import Mat9
from sim_bridge.plant.state import VehicleState

Array = NDArray[np.float64]

_ORTHO_TOL = 1e-6  # as VehicleState: rejects "not a rotation", not round-off


def _frozen(x: ArrayLike, shape: tuple[int, ...], name: str) -> Array:
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"BatchState.{name}: expected numbers of shape {shape}, got {type(x).__name__}") from None
    if arr.shape != shape:
        raise ValueError(f"BatchState.{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(shape[0], -1)), axis=1))
        raise ValueError(f"BatchState.{name}: non-finite value(s) for vehicle(s) {bad[:10].tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class BatchState:
    """States of N vehicles at a common time ``t``; fields as :class:`VehicleState` with a leading N axis.

    Attributes:
        t: simulated time (s), shared.
        position: (N, 3) m, world NED.
        velocity: (N, 3) m/s, world NED.
        R: (N, 3, 3) attitude, body FRD to world NED.
        omega: (N, 3) body angular velocity (rad/s).
        motors: (N, n) delivered normalized rotor thrust in [0, 1].

    The constructor copies and freezes the arrays and raises ``ValueError`` on
    a wrong shape, a non-finite value, a non-rotation ``R`` or motors outside [0, 1].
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
            raise ValueError(f"BatchState.t: must be finite, got {self.t!r}")
        object.__setattr__(self, "t", t)
        pos = np.asarray(self.position)
        if pos.ndim != 2 or pos.shape[0] < 1:
            raise ValueError(f"BatchState.position: expected shape (N, 3) with N >= 1, got {pos.shape}")
        n = pos.shape[0]
        m = np.asarray(self.motors)
        if m.ndim != 2 or m.shape[0] != n:
            raise ValueError(f"BatchState.motors: expected shape ({n}, n_rotors), got {m.shape}")
        object.__setattr__(self, "position", _frozen(self.position, (n, 3), "position"))
        object.__setattr__(self, "velocity", _frozen(self.velocity, (n, 3), "velocity"))
        object.__setattr__(self, "omega", _frozen(self.omega, (n, 3), "omega"))
        r = _frozen(self.R, (n, 3, 3), "R")
        ortho = np.max(np.abs(np.einsum("nki,nkj->nij", r, r) - np.eye(3)), axis=(1, 2))
        bad = np.flatnonzero((ortho > _ORTHO_TOL) | (np.linalg.det(r) <= 0.0))
        if bad.size:
            raise ValueError(f"BatchState.R: not a rotation matrix for vehicle(s) {bad[:10].tolist()}")
        object.__setattr__(self, "R", r)
        motors = _frozen(self.motors, m.shape, "motors")
        if np.any(motors < 0.0) or np.any(motors > 1.0):
            raise ValueError("BatchState.motors: normalized thrust must be in [0, 1]")
        object.__setattr__(self, "motors", motors)

    @property
    def n(self) -> int:
        """Number of vehicles N."""
        return int(self.position.shape[0])

    @classmethod
    def from_states(cls, states: Sequence[VehicleState]) -> BatchState:
        """Stack single-vehicle states that share one time ``t``."""
        if len(states) == 0:
            raise ValueError("BatchState.from_states: need at least one state")
        t = states[0].t
        if any(s.t != t for s in states):
            raise ValueError("BatchState.from_states: all states must have the same time t")
        return cls(
            t,
            np.stack([s.position for s in states]),
            np.stack([s.velocity for s in states]),
            np.stack([s.R for s in states]),
            np.stack([s.omega for s in states]),
            np.stack([s.motors for s in states]),
        )

    def vehicle(self, i: int) -> VehicleState:
        """The state of vehicle ``i`` as a :class:`VehicleState`."""
        return VehicleState(self.t, self.position[i], self.velocity[i], self.R[i], self.omega[i], self.motors[i])

    @classmethod
    def _unchecked(
        cls, t: float, position: Array, velocity: Array, R: Array, omega: Array, motors: Array
    ) -> BatchState:
        """Fast constructor for the plant's own (already checked) output: freezes, no copies."""
        self = object.__new__(cls)
        for name, arr in (
            ("position", position),
            ("velocity", velocity),
            ("R", R),
            ("omega", omega),
            ("motors", motors),
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "t", t)
        return self


class BatchQuadrotor:
    """N vehicles of one airframe, stepped together (model: :mod:`sim_bridge.plant.quadrotor`).

    Args:
        airframe: the shared airframe.
        n: number of vehicles N (>= 1).
        integrator: ``"paper"`` (default) or ``"lgvi"``.
        motor_time_constant: s; ``None`` takes the airframe's, 0 disables the lag.
        disturbance: ``None``, a :class:`SinusoidDisturbance` (same ``D(t)`` for
            every vehicle), or a callable ``(t, BatchState) -> (3,) or (N, 3)``.
        ground: model the ground plane ``z = 0``.
    """

    def __init__(
        self,
        airframe: Airframe,
        n: int,
        integrator: str = "paper",
        motor_time_constant: float | None = None,
        disturbance: DisturbanceLike = None,
        ground: bool = True,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n: expected a vehicle count >= 1, got {n!r}")
        # The single-vehicle plant validates the parameters and holds B, the
        # integrator and the hover solution: one copy of the model's constants.
        self._single = Quadrotor(airframe, integrator, motor_time_constant, disturbance, ground)
        self.n = int(n)
        self.airframe = airframe
        self.rotation = self._single.rotation
        self.motor_time_constant = self._single.motor_time_constant
        self.disturbance = disturbance
        self.ground = self._single.ground
        self.effectiveness = self._single.effectiveness
        self.n_rotors = self._single.n_rotors
        self._b_torque_t = np.ascontiguousarray(self.effectiveness[:3].T)  # (n_rotors, 3)
        self._b_force_t = np.ascontiguousarray(self.effectiveness[3:].T)  # (n_rotors, 3)
        self._mass = float(airframe.mass)
        self._g = float(airframe.gravity)
        self._fac = float(airframe.thr_mdl_fac)

    @property
    def integrator(self) -> str:
        return self.rotation.name

    def hover_commands(self) -> Array:
        """(N, n) commands that hover every vehicle level (rows of :meth:`Quadrotor.hover_commands`)."""
        return np.tile(self._single.hover_commands(), (self.n, 1))

    def initial_states(
        self,
        positions: ArrayLike,
        yaw: ArrayLike = 0.0,
        *,
        velocities: ArrayLike | None = None,
        omegas: ArrayLike | None = None,
        motors: ArrayLike | None = None,
        t: float = 0.0,
    ) -> BatchState:
        """States at ``positions`` (N, 3) m NED, level, headings ``yaw`` (N,) or scalar (rad), at rest.

        ``motors`` (N, n): ``None`` gives, per vehicle, the hover thrust in the
        air (``z < 0``) and zero on the ground, as :meth:`Quadrotor.initial_state`.
        """
        pos = np.array(positions, dtype=float)
        if pos.shape != (self.n, 3):
            raise ValueError(f"positions: expected shape ({self.n}, 3), got {pos.shape}")
        yaws = np.broadcast_to(np.asarray(yaw, dtype=float), (self.n,))
        r = np.stack([matrix_from_euler_zyx(0.0, 0.0, float(y)) for y in yaws])
        if motors is None:
            hover = np.asarray(command_to_thrust(self._single.hover_commands(), self._fac))
            motors = np.where((pos[:, 2] < 0.0)[:, None], hover[None, :], 0.0)
        zeros = np.zeros((self.n, 3))
        # BatchState copies and checks what it is given (shapes, finiteness).
        return BatchState(
            t,
            pos,
            zeros if velocities is None else cast(Array, velocities),
            r,
            zeros if omegas is None else cast(Array, omegas),
            cast(Array, motors),
        )

    # ------------------------------------------------------------------ steps

    def step(self, states: BatchState, commands: ArrayLike, h: float) -> BatchState:
        """Advance every vehicle by ``h`` (s) under its rotor commands ``u`` (N, n), clipped to [0, 1].

        Raises:
            ValueError: NaN/inf or wrongly shaped commands, a non-finite or
                wrongly sized state, ``h`` not finite and > 0.
        """
        h = check_step(h)
        self._check_states(states)
        u = np.asarray(commands, dtype=float)
        if u.shape != (self.n, self.n_rotors):
            raise ValueError(f"commands: expected shape ({self.n}, {self.n_rotors}), got {u.shape}")
        if not np.isfinite(u.sum()) and not np.all(np.isfinite(u)):
            bad = np.flatnonzero(~np.all(np.isfinite(u), axis=1))
            raise ValueError(f"commands: non-finite value(s) for vehicle(s) {bad[:10].tolist()}")
        u = np.minimum(np.maximum(u, 0.0), 1.0)  # clip; np.clip's wrapper costs more than the work
        fac = self._fac
        tc = u * ((1.0 - fac) + fac * u)  # PX4 thrust model, as mixer.thrust_curve
        e, k = lag_factors(h, self.motor_time_constant)
        if e == 0.0:
            t_mean = t_next = tc
        else:
            diff = states.motors - tc
            t_next = tc + diff * e
            t_mean = tc + diff * k
        torque = t_mean @ self._b_torque_t  # (N, 3)
        force = t_mean @ self._b_force_t  # (N, 3)
        return self._advance(states, force, torque, h, t_next)

    def step_wrench(self, states: BatchState, thrust: ArrayLike, torque: ArrayLike, h: float) -> BatchState:
        """Advance every vehicle by ``h`` (s) under collective thrust ``f`` (N,) N (body ``-z``) and torque (N, 3) N m.

        ``motors`` is carried over unchanged.

        Raises:
            ValueError: non-finite or wrongly shaped thrust/torque, a bad state, bad ``h``.
        """
        h = check_step(h)
        self._check_states(states)
        f = np.asarray(thrust, dtype=float)
        tq = np.array(torque, dtype=float)
        if f.shape != (self.n,):
            raise ValueError(f"thrust: expected shape ({self.n},), got {f.shape}")
        if tq.shape != (self.n, 3):
            raise ValueError(f"torque: expected shape ({self.n}, 3), got {tq.shape}")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(tq))):
            raise ValueError("thrust/torque: non-finite value(s)")
        force = np.zeros((self.n, 3))
        force[:, 2] = -f
        return self._advance(states, force, tq, h, states.motors)

    # ------------------------------------------------------------------ internals

    def _check_states(self, states: BatchState) -> None:
        if not isinstance(states, BatchState):
            raise ValueError(f"states: expected a BatchState, got {type(states).__name__}")
        if states.n != self.n or states.motors.shape[1] != self.n_rotors:
            raise ValueError(
                f"states: expected {self.n} vehicles with {self.n_rotors} rotors, "
                f"got {states.n} with {states.motors.shape[1]}"
            )
        for name in ("position", "velocity", "R", "omega"):
            arr = getattr(states, name)
            # A sum is finite iff every term is (barring overflow, which the exact test then clears).
            if not np.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
                raise ValueError(f"states.{name}: non-finite value(s)")

    def _disturbance(self, states: BatchState) -> Any:
        dist = self.disturbance
        if dist is None:
            return 0.0
        if isinstance(dist, SinusoidDisturbance):
            return np.array(dist.value_floats(states.t))
        d = np.asarray(dist(states.t, states), dtype=float)
        if d.shape not in ((3,), (self.n, 3)) or not np.all(np.isfinite(d)):
            raise ValueError(
                f"disturbance(t={states.t}) must return (3,) or ({self.n}, 3) finite N m, got shape {d.shape}"
            )
        return d

    def _advance(self, states: BatchState, force: Array, torque: Array, h: float, motors_next: Array) -> BatchState:
        n = self.n
        torque = torque + self._disturbance(states)
        R, p, v, w = states.R, states.position, states.velocity, states.omega
        # Component views; contiguous when the state came from this plant (see _pack).
        r: Mat9 = (
            R[:, 0, 0],
            R[:, 0, 1],
            R[:, 0, 2],
            R[:, 1, 0],
            R[:, 1, 1],
            R[:, 1, 2],
            R[:, 2, 0],
            R[:, 2, 1],
            R[:, 2, 2],
        )
        r1, w1 = self.rotation.step_components(
            r, (w[:, 0], w[:, 1], w[:, 2]), (torque[:, 0], torque[:, 1], torque[:, 2]), h
        )

        # Translation, semi-implicit Euler with R_k (quadrotor.py, step 5).
        fx, fy, fz = force[:, 0], force[:, 1], force[:, 2]
        inv_m = 1.0 / self._mass
        ax = (r[0] * fx + r[1] * fy + r[2] * fz) * inv_m
        ay = (r[3] * fx + r[4] * fy + r[5] * fz) * inv_m
        az = self._g + (r[6] * fx + r[7] * fy + r[8] * fz) * inv_m
        vx, vy, vz = v[:, 0] + h * ax, v[:, 1] + h * ay, v[:, 2] + h * az
        px, py, pz = p[:, 0] + h * vx, p[:, 1] + h * vy, p[:, 2] + h * vz

        if self.ground:
            contact = pz >= 0.0
            if contact.any():
                # Same rules as the single plant (quadrotor.py, step 6).
                pz = np.where(contact, 0.0, pz)
                rest = contact & (az >= 0.0)
                was_resting = rest & (p[:, 2] >= 0.0)
                px, py = np.where(was_resting, p[:, 0], px), np.where(was_resting, p[:, 1], py)
                vx, vy = np.where(rest, 0.0, vx), np.where(rest, 0.0, vy)
                vz = np.where(rest | (contact & (vz > 0.0)), 0.0, vz)
                w1 = tuple(np.where(rest, 0.0, x) for x in w1)  # type: ignore[assignment]
                if rest.any():
                    level = _level_with_heading_components(r1)
                    r1 = tuple(np.where(rest, lv, x) for lv, x in zip(level, r1))  # type: ignore[assignment]

        p_out, v_out, w_out = _pack3(px, py, pz, n), _pack3(vx, vy, vz, n), _pack3(*w1, n)
        r_buf = np.empty((3, 3, n))
        for i in range(3):
            for k in range(3):
                r_buf[i, k] = r1[3 * i + k]
        r_out = r_buf.transpose(2, 0, 1)
        for name, arr in (("position", p_out), ("velocity", v_out), ("R", r_buf), ("omega", w_out)):
            if not np.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
                raise ValueError(f"batch plant step produced a non-finite {name} (h = {h} s too large?)")
        return BatchState._unchecked(states.t + h, p_out, v_out, r_out, w_out, motors_next)


def _pack3(x: Array, y: Array, z: Array, n: int) -> Array:
    """(N, 3) view of a (3, N) buffer: the next step reads contiguous components."""
    buf = np.empty((3, n))
    buf[0], buf[1], buf[2] = x, y, z
    return buf.T


def _level_with_heading_components(r: Sequence[Array]) -> tuple[Array, ...]:
    """Entries of ``Rz(yaw)`` with each ``R``'s heading; as ``quadrotor._level_with_heading``."""
    c, s = r[0], r[3]  # body x in world
    nrm = np.hypot(c, s)
    vertical = nrm < 1e-9  # body x vertical: heading from body y = (-sin, cos)
    c, s = np.where(vertical, r[4], c), np.where(vertical, -r[1], s)
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm = np.hypot(c, s)
        c, s = c / nrm, s / nrm
    zero, one = np.zeros_like(c), np.ones_like(c)
    return (c, -s, zero, s, c, zero, zero, zero, one)


__all__ = ["BatchQuadrotor", "BatchState"]
