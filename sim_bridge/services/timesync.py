"""Time synchronisation: TIMESYNC and PING (PX4 ``MavlinkTimesync``, ``handle_message_ping``).

The vehicle's clock is simulated time: a TIMESYNC request (``tc1 == 0``) is answered with
``tc1`` = simulated time in ns and ``ts1`` echoed; a PING request (targets 0/0) goes back
to its sender with its time and sequence.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.services.base import Service, handles

M = mavlink2


class TimesyncService(Service):
    """TIMESYNC and PING (module docstring)."""

    @handles(M.MAVLINK_MSG_ID_TIMESYNC)
    def timesync(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``MavlinkTimesync``: answer requests (tc1 == 0) with our time in ns."""
        if msg.tc1 == 0:
            link.send(M.MAVLink_timesync_message(self.ep.sim.t_us * 1000, msg.ts1))

    @handles(M.MAVLINK_MSG_ID_PING)
    def ping(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``handle_message_ping``: a request (targets 0/0) goes back to its sender."""
        if msg.target_system == 0 and msg.target_component == 0:
            link.send(M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
