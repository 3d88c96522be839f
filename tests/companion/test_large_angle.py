"""Large-angle regulation: from rest at 170 and 179 deg about each principal axis and 20 random axes,
the geometric PID (paper-helix gains) reaches and stays below 1 deg within 3 s.

Attitude loop alone on the plant (``sim_bridge.plant.Quadrotor.step_wrench``, the paper's explicit
rotation scheme, gravity cancelled by thrust m g and no ground so translation does not matter), the
paper's J, hover reference (R_d = I, Omega_d = dOmega_d = 0). Control at 250 Hz, plant at 1 kHz.

Near 180 deg about a principal axis e_i, S_K is (tr K - k_i) sin(theta) e_i, nearly zero: the
restoring torque at 179 deg is only k_P (tr K - k_i) sin(1 deg) ~ 0.3 N m. The 3 s budget has to
cover that slow escape from the neighbourhood of the critical point (Lemma 1's Morse function has
its saddles and maximum at the rotations by pi about e_1, e_2, e_3).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.attitude import AttitudeReference, GeometricPID
from geopid.scenario import load_scenario
from geopid.so3 import angle, exp
from mixer.airframe import default_airframe
from sim_bridge.plant import Quadrotor

AF = default_airframe()
G = load_scenario("paper-helix").control.attitude_gains
DT, SUB, T_END, BUDGET = 0.004, 4, 4.0, 3.0

_rng = np.random.default_rng(170179)
AXES = [np.eye(3)[i] for i in range(3)] + [v / np.linalg.norm(v) for v in _rng.normal(size=(20, 3))]
REF = AttitudeReference.constant(np.eye(3))


def settling_time(ctrl: GeometricPID, axis: np.ndarray, deg: float) -> tuple[float, float]:
    """(time after which the error stays < 1 deg, error at T_END), both from a 4 s run."""
    quad = Quadrotor(AF, integrator="paper", ground=False)
    s = quad.initial_state(position=(0.0, 0.0, -100.0), R=exp(axis * math.radians(deg)))
    last_above = 0.0
    err = 180.0
    for k in range(int(round(T_END / DT))):
        tau = ctrl.update(s.R, s.omega, REF, DT)
        for _ in range(SUB):
            s = quad.step_wrench(s, AF.weight, tau, DT / SUB)
        err = math.degrees(angle(s.R))
        if err >= 1.0:
            last_above = (k + 1) * DT
    return last_above, err


@pytest.mark.parametrize("variant", ["corrected", "paper"])
@pytest.mark.parametrize("deg", [170.0, 179.0])
def test_large_angle_settles_within_3s(variant: str, deg: float) -> None:
    times = []
    for axis in AXES:
        ctrl = GeometricPID(AF.inertia, G.K, G.k_P, G.k_D, G.k_I, variant=variant)
        t_s, err_end = settling_time(ctrl, axis, deg)
        times.append(t_s)
        assert t_s <= BUDGET, f"{variant}, {deg} deg about {axis.round(3)}: settles at {t_s:.2f} s"
        assert err_end < 0.05  # converging, not just dipping below 1 deg
    worst = int(np.argmax(times))
    print(
        f"{variant} {deg:.0f} deg: settling max {max(times):.3f} s (axis {AXES[worst].round(3)}), "
        f"principal axes {[round(x, 3) for x in times[:3]]}, median {np.median(times):.3f} s"
    )
