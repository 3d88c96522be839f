"""Mode setting: MAV_CMD_DO_SET_MODE and the SET_MODE message.

DO_SET_MODE (PX4 Commander ``VEHICLE_CMD_DO_SET_MODE``): p1 base mode; with bit 0
(``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``) p2 is the PX4 main mode and p3 the sub mode
(:mod:`geopid.mavlink.px4_modes`); without it, the base-mode flags pick a mode as PX4's
"use base mode" branch does. Parameters that are not finite are refused by the vehicle.

SET_MODE is handled as DO_SET_MODE and acknowledged as that command, as PX4 does
(``MavlinkReceiver::handle_message_set_mode`` republishes it as a ``vehicle_command``).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from geopid.mavlink.px4_modes import decode_custom_mode
from sim_bridge.link import Link
from sim_bridge.modes import Mode, Result
from sim_bridge.services.base import CommandRequest, Service, command, handles

M = mavlink2


class ModeService(Service):
    """DO_SET_MODE and SET_MODE (module docstring)."""

    @command(M.MAV_CMD_DO_SET_MODE)
    def do_set_mode(self, req: CommandRequest) -> Result:
        """PX4 Commander ``VEHICLE_CMD_DO_SET_MODE``."""
        p = req.p
        v, sim = self.ep.sim.vehicle, self.ep.sim
        if not all(math.isfinite(x) for x in p[:3]):
            return v.request_mode(sim.t, sim.state, None, "(non-finite parameters)")
        base = int(p[0]) & 0xFF
        if base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            main, sub = int(p[1]) & 0xFF, int(p[2]) & 0xFF
            return v.request_mode(sim.t, sim.state, Mode.from_px4(main, sub), f"main {main} sub {sub}")
        # Base mode only (PX4's "use base mode" branch).
        if base & M.MAV_MODE_FLAG_AUTO_ENABLED:
            mode: Mode | None = Mode.MISSION
        elif base & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
            if base & M.MAV_MODE_FLAG_GUIDED_ENABLED:
                mode = Mode.POSCTL
            elif base & M.MAV_MODE_FLAG_STABILIZE_ENABLED:
                mode = Mode.STABILIZED
            else:
                mode = Mode.MANUAL
        else:
            return Result.ACCEPTED  # nothing asked
        return v.request_mode(sim.t, sim.state, mode)

    @handles(M.MAVLINK_MSG_ID_SET_MODE)
    def set_mode(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """SET_MODE: PX4 handles it as DO_SET_MODE (``handle_message_set_mode``)."""
        ep = self.ep
        if not ep.for_us(msg.target_system):
            ep.counters.commands_other_target += 1
            return
        main, sub = decode_custom_mode(msg.custom_mode)
        p = (float(msg.base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0)
        result = ep.commands.run(CommandRequest(link, M.MAV_CMD_DO_SET_MODE, p, None, msg))
        ep.ack(link, msg, M.MAV_CMD_DO_SET_MODE, result)
