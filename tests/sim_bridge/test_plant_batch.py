"""Batch plant: agrees with the single-vehicle plant, conserves what it should, checks its input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geopid.so3 import exp
from mixer.airframe import default_airframe
from sim_bridge.plant import Quadrotor, SinusoidDisturbance, VehicleState
from sim_bridge.plant.batch import BatchQuadrotor, BatchState

AF = default_airframe()
H = 0.01
DIST = SinusoidDisturbance([0.10, -0.06, 0.04], [0.05, 0.05, 0.02], math.pi, [0.0, math.pi / 2, math.pi / 4])


def _random_states(quad: Quadrotor, rng: np.random.Generator, n: int) -> list[VehicleState]:
    """Random attitudes, rates, velocities and motors; vehicle 0 rests on the ground, vehicle 1 is about to land."""
    states = []
    for i in range(n):
        pos = rng.normal(size=3) + np.array([0.0, 0.0, -3.0])
        vel = rng.normal(size=3)
        R = exp(rng.normal(size=3))
        if i == 0:
            pos[2], vel, R = 0.0, np.zeros(3), exp(np.array([0.0, 0.0, 0.8]))
        if i == 1:
            pos[2], vel[2] = -0.02, 2.0
        states.append(
            quad.initial_state(
                pos, velocity=vel, omega=rng.normal(size=3) * 2.0, R=R, motors=rng.uniform(0.2, 0.6, size=4)
            )
        )
    return states


def _max_diff(batch: BatchState, singles: list[VehicleState]) -> float:
    d = 0.0
    for i, s in enumerate(singles):
        for name in ("position", "velocity", "R", "omega", "motors"):
            d = max(d, float(np.max(np.abs(getattr(batch, name)[i] - getattr(s, name)))))
    assert all(batch.t == s.t for s in singles)
    return d


@pytest.mark.parametrize("integrator", ["paper", "lgvi"])
@pytest.mark.parametrize("mode", ["commands", "wrench"])
def test_batch_agrees_with_single_vehicle_plant(integrator: str, mode: str) -> None:
    rng = np.random.default_rng(7)
    n = 6
    quad = Quadrotor(AF, integrator=integrator, disturbance=DIST)  # airframe motor lag 0.02 s
    bq = BatchQuadrotor(AF, n, integrator=integrator, disturbance=DIST)
    singles = _random_states(quad, rng, n)
    batch = BatchState.from_states(singles)
    hover = quad.hover_commands()
    contacts = 0
    for _ in range(100):
        if mode == "commands":
            u = np.clip(hover + 0.05 * rng.normal(size=(n, 4)), -0.1, 1.1)  # some outside [0, 1]: clipped
            u[0] = 0.5 * hover  # vehicle 0 stays on the ground
            singles = [quad.step(s, u[i], H) for i, s in enumerate(singles)]
            batch = bq.step(batch, u, H)
        else:
            f = AF.weight * (1.0 + 0.1 * rng.normal(size=n))
            f[0] = 0.5 * AF.weight
            tq = 0.05 * rng.normal(size=(n, 3))
            singles = [quad.step_wrench(s, f[i], tq[i], H) for i, s in enumerate(singles)]
            batch = bq.step_wrench(batch, f, tq, H)
        contacts += sum(s.position[2] == 0.0 for s in singles)
        assert _max_diff(batch, singles) < 1e-12
    assert contacts > 100  # the ground model was exercised (vehicle 0 all along, vehicle 1 on landing)


def test_batch_tumbling_conserves_momentum_and_orthogonality() -> None:
    rng = np.random.default_rng(8)
    n = 50
    bq = BatchQuadrotor(AF, n, ground=False)
    J = AF.inertia
    s = bq.initial_states(np.zeros((n, 3)) - 10.0, omegas=rng.normal(size=(n, 3)) * 3.0)
    l0 = np.einsum("nij,jk,nk->ni", s.R, J, s.omega)
    zero_f, zero_t = np.zeros(n), np.zeros((n, 3))
    for _ in range(2000):
        s = bq.step_wrench(s, zero_f, zero_t, H)
    l1 = np.einsum("nij,jk,nk->ni", s.R, J, s.omega)
    assert np.max(np.linalg.norm(l1 - l0, axis=1) / np.linalg.norm(l0, axis=1)) < 1e-12
    assert np.max(np.abs(np.einsum("nki,nkj->nij", s.R, s.R) - np.eye(3))) < 1e-13


def test_batch_hover_and_layout() -> None:
    n = 4
    bq = BatchQuadrotor(AF, n)
    positions = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, -2.0], [0.0, 3.0, -4.0], [0.0, 0.0, 0.0]])
    s0 = bq.initial_states(positions, yaw=[0.0, 0.5, 1.0, 1.5])
    np.testing.assert_array_equal(s0.motors[3], np.zeros(4))  # on the ground: motors off
    s = s0
    u = bq.hover_commands()
    assert u.shape == (n, 4)
    for _ in range(300):
        s = bq.step(s, u, H)
    assert np.max(np.abs(s.position - positions)) < 1e-9
    v = s.vehicle(2)
    assert isinstance(v, VehicleState) and v.t == pytest.approx(3.0)
    np.testing.assert_array_equal(v.R, s.R[2])
    with pytest.raises(ValueError):
        s.position[0, 0] = 1.0  # frozen


def test_batch_invalid_inputs_raise_value_error() -> None:
    n = 3
    bq = BatchQuadrotor(AF, n)
    s = bq.initial_states(np.zeros((n, 3)) - 1.0)
    u = bq.hover_commands()
    bad = u.copy()
    bad[1, 2] = math.nan
    with pytest.raises(ValueError, match="commands"):
        bq.step(s, bad, H)
    with pytest.raises(ValueError, match="commands"):
        bq.step(s, u[:2], H)
    for h in (0.0, -0.01, math.nan):
        with pytest.raises(ValueError, match="step h"):
            bq.step(s, u, h)
    with pytest.raises(ValueError, match="thrust"):
        bq.step_wrench(s, np.full(n, math.inf), np.zeros((n, 3)), H)
    with pytest.raises(ValueError, match="vehicles"):
        BatchQuadrotor(AF, 2).step(s, u[:2], H)
    with pytest.raises(ValueError, match="velocity"):
        vel = np.zeros((n, 3))
        vel[2, 0] = math.nan
        BatchState(0.0, s.position, vel, s.R, s.omega, s.motors)
    with pytest.raises(ValueError, match="rotation"):
        BatchState(0.0, s.position, s.velocity, s.R * 2.0, s.omega, s.motors)
    with pytest.raises(ValueError, match="n"):
        BatchQuadrotor(AF, 0)
