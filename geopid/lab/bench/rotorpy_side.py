"""The rotorpy 3.0 baselines: ``Multirotor.step`` and ``SE3Control.update``.

rotorpy's conventions (world z up, quaternion ``[x, y, z, w]``, state and
control as dicts) are its own; we only time it, so it flies its own vehicle
(AscTec Hummingbird parameters, rotorpy's default) on its own closed loop: its
SE3 controller on a helix of the paper's shape (radius 1 m, period 10 s,
climbing 0.2 m/s), starting 1 m off, at the same step ``h`` as ours. Drag
(``aero=True``) is rotorpy's default and stays on.
"""

from __future__ import annotations

import importlib
import math
from typing import Any

import numpy as np

W = 2.0 * math.pi / 10.0  # angular rate of the helix (rad/s): period 10 s


def available() -> bool:
    """rotorpy imports (it is an optional extra: ``pip install .[bench]``)."""
    try:
        importlib.import_module("rotorpy")
    except ImportError:
        return False
    return True


def version() -> str | None:
    """rotorpy's installed version, or None."""
    try:
        from importlib.metadata import version as v

        return v("rotorpy")
    except Exception:
        return None


def flat_helix(t: float) -> dict[str, Any]:
    """rotorpy flat output of the paper-shaped helix (ENU: climbing is +z)."""
    c, s = math.cos(W * t), math.sin(W * t)
    return {
        "x": np.array((c, s, 2.0 + 0.2 * t)),
        "x_dot": np.array((-W * s, W * c, 0.2)),
        "x_ddot": np.array((-W * W * c, -W * W * s, 0.0)),
        "x_dddot": np.array((W**3 * s, -(W**3) * c, 0.0)),
        "x_ddddot": np.array((W**4 * c, W**4 * s, 0.0)),
        "yaw": math.atan2(math.sin(W * t + math.pi / 2), math.cos(W * t + math.pi / 2)),
        "yaw_dot": W,
    }


class RotorpyLoop:
    """rotorpy's vehicle and SE3 controller on the helix; records states for replay.

    Args:
        h: step (s).
        n: number of steps to record.
    """

    def __init__(self, h: float, n: int) -> None:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor

        self.h = float(h)
        self.params = quad_params
        self.vehicle = Multirotor(quad_params)
        self.controller = SE3Control(quad_params)
        x0 = {k: np.array(v, dtype=float) for k, v in self.vehicle.initial_state.items()}
        x0["x"] = np.array((0.0, 0.0, 2.0))  # 1 m from b_d(0) = (1, 0, 2)
        self.x0 = x0
        # Record a closed-loop flight: (t, state, flat output, control) per step.
        self.samples: list[tuple[float, dict[str, Any], dict[str, Any], dict[str, Any]]] = []
        state = x0
        for k in range(int(n)):
            t = k * self.h
            flat = flat_helix(t)
            u = self.controller.update(t, state, flat)
            self.samples.append((t, state, flat, u))
            state = self.vehicle.step(state, u, self.h)

    def steps(self, n: int) -> None:
        """``n`` calls of ``Multirotor.step``, replaying the recorded states and commands.

        Each call starts from a recorded closed-loop state, so every step is a
        real flight step (RK45's work depends on the motion).
        """
        step, h, samples = self.vehicle.step, self.h, self.samples
        m = len(samples)
        for k in range(n):
            _t, state, _flat, u = samples[k % m]
            step(state, u, h)

    def controller_updates(self, n: int) -> None:
        """``n`` calls of ``SE3Control.update(t, state, flat_output)`` on the recorded flight."""
        upd, samples = self.controller.update, self.samples
        m = len(samples)
        for k in range(n):
            t, state, flat, _u = samples[k % m]
            upd(t, state, flat)
