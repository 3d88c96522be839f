"""Failure injection: MAV_CMD_INJECT_FAILURE for the motors (PX4 ``VEHICLE_CMD_INJECT_FAILURE``).

p1 unit (``FAILURE_UNIT_SYSTEM_MOTOR`` only, else UNSUPPORTED), p2 type (``FAILURE_TYPE_OK``
= repair, ``_OFF`` = stuck at 0, ``_STUCK`` = held at its command; ours: p4 in (0, 1]
holds it at p4, so p4 = 1 is stuck at full), p3 instance (1..n, 0 all). Needs
``SYS_FAILURE_EN = 1`` (else DENIED, as PX4). The faults start at the current
simulated time (:meth:`sim_bridge.sim.Simulation.schedule_motor_fault`).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.modes import Result, Severity
from sim_bridge.services.base import CommandRequest, Service, command
from sim_bridge.sim import MotorFault

M = mavlink2


class FailureInjection(Service):
    """MAV_CMD_INJECT_FAILURE (module docstring)."""

    @command(M.MAV_CMD_INJECT_FAILURE)
    def inject_failure(self, req: CommandRequest) -> Result:
        p, ep = req.p, self.ep
        sim = ep.sim
        if not all(math.isfinite(x) for x in p[:3]) or int(p[0]) != M.FAILURE_UNIT_SYSTEM_MOTOR:
            return Result.UNSUPPORTED
        if int(sim.params["SYS_FAILURE_EN"]) != 1:
            ep.statustext(Severity.WARNING, "Failure injection disabled (SYS_FAILURE_EN = 0)", limited=True)
            return Result.DENIED
        kind_code, instance, n = int(p[1]), int(p[2]), sim.airframe.n_rotors
        if kind_code not in (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK):
            return Result.UNSUPPORTED
        if not 0 <= instance <= n:
            ep.statustext(Severity.WARNING, f"Failure injection: no motor {instance} (1..{n}, 0 all)", limited=True)
            return Result.DENIED
        rotors = range(n) if instance == 0 else (instance - 1,)
        if kind_code == M.FAILURE_TYPE_OK:
            for r in rotors:
                sim.clear_motor_faults(r)
            return Result.ACCEPTED
        value = p[3] if (kind_code == M.FAILURE_TYPE_STUCK and math.isfinite(p[3]) and 0.0 < p[3] <= 1.0) else None
        kind = "off" if kind_code == M.FAILURE_TYPE_OFF else ("full" if value == 1.0 else "stuck")
        try:
            for r in rotors:
                sim.schedule_motor_fault(MotorFault(r, kind, sim.t_us, None if kind == "full" else value))
        except ValueError as err:
            ep.statustext(Severity.WARNING, f"Failure injection refused: {err}", limited=True)
            return Result.DENIED
        return Result.ACCEPTED
