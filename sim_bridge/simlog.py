"""``--log PATH``: the vehicle's state after every physics step, one CSV row each.

Columns: ``t_us`` (simulated time), position ``x y z`` (m, NED), velocity
``vx vy vz`` (m/s, NED), attitude ``qw qx qy qz`` (body FRD to NED), body rates
``p q r`` (rad/s, FRD), delivered rotor thrust ``t0..`` (normalized), rotor
commands ``u0..``, ``armed`` (0/1), ``mode`` (PX4 name), ``landed`` (MAV_LANDED_STATE),
``orth_err`` (``max |R^T R - I|`` of the plant's rotation matrix: the quaternion
columns are normalised, so they cannot show a drift off SO(3)).

Floats are written with ``repr`` (shortest exact round trip), so two runs give
byte-identical files exactly when their states are bit-identical.
"""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

import numpy as np

from geopid.so3 import quat_from_matrix
from sim_bridge.sim import Simulation

_I3 = np.eye(3)


class StateLog:
    """CSV writer of the per-step state (module docstring)."""

    def __init__(self, path: str | Path, n_rotors: int) -> None:
        p = Path(path)
        if p.parent and not p.parent.exists():
            p.parent.mkdir(parents=True, exist_ok=True)
        self._f: TextIO = p.open("w", buffering=1 << 20)
        cols = ["t_us", "x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r"]
        cols += [f"t{i}" for i in range(n_rotors)] + [f"u{i}" for i in range(n_rotors)]
        cols += ["armed", "mode", "landed", "orth_err"]
        self._f.write(",".join(cols) + "\n")
        self.rows = 0

    def write(self, sim: Simulation) -> None:
        s = sim.state
        q = quat_from_matrix(s.R)
        v = sim.vehicle
        vals = [
            *s.position.tolist(),
            *s.velocity.tolist(),
            *q.tolist(),
            *s.omega.tolist(),
            *s.motors.tolist(),
            *sim.actuation.commands.tolist(),
        ]
        orth = float(np.max(np.abs(s.R.T @ s.R - _I3)))
        self._f.write(
            f"{sim.t_us},"
            + ",".join(map(repr, vals))
            + f",{int(v.armed)},{v.mode.name},{int(v.landed_state())},{orth!r}\n"
        )
        self.rows += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()
