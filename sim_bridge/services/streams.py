"""Stream control: SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES.

PX4 ``MavlinkReceiver::set_message_interval`` / ``get_message_interval`` /
``handle_message_command_long`` (REQUEST_MESSAGE). The streams themselves (ids, default
rates, builders) are registered in :mod:`sim_bridge.telemetry`; each link has its own
:class:`~sim_bridge.telemetry.StreamScheduler`.

======================  ==========================================================
command                 parameters, and what we refuse
======================  ==========================================================
SET_MESSAGE_INTERVAL    p1 message id, p2 interval us (-1 off, 0 default); not
                        finite or above 2^31-1 us: DENIED; in lockstep an
                        ODOMETRY tick above 1 s: DENIED; not a stream: UNSUPPORTED
GET_MESSAGE_INTERVAL    answers MESSAGE_INTERVAL (-1: off)
REQUEST_MESSAGE         p1 message id (AUTOPILOT_VERSION and every stream)
REQUEST_AUTOPILOT_...   AUTOPILOT_VERSION
======================  ==========================================================

In lockstep the offboard link's ODOMETRY interval is the lockstep tick: setting it sets the
tick (rounded to whole physics steps), and it cannot be switched off.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.lockstep import round_tick
from sim_bridge.modes import Result, Severity
from sim_bridge.services.base import CommandRequest, Service, command
from sim_bridge.telemetry import STREAMABLE

M = mavlink2

INT32_MAX = 2**31 - 1
# Longest lockstep tick a client may ask for (us): one set-point steps a whole tick inside
# its handler, so a tick of minutes would stall the vehicle (no heartbeats) that long.
MAX_LOCKSTEP_TICK_US = 1_000_000


def _msg_id(p: float) -> int:
    return int(p) if math.isfinite(p) else -1


class StreamService(Service):
    """The stream-rate and request commands (module docstring)."""

    @command(M.MAV_CMD_SET_MESSAGE_INTERVAL)
    def set_message_interval(self, req: CommandRequest) -> Result:
        """MAV_CMD_SET_MESSAGE_INTERVAL: p2 the interval (us), -1 (any negative, as PX4) off, 0 default.

        PX4 (``MavlinkReceiver::set_message_interval``) turns the float interval into a rate
        and answers FAILED only for a stream it does not have; it does not check the range
        (a huge interval overflows its int conversion in ``Mavlink::configure_stream``).
        Ours refuses, with DENIED (MAV_RESULT: "invalid parameters"), an interval that is not
        finite or that MESSAGE_INTERVAL.interval_us (int32) could not report: above 2^31-1 us
        (S2: GET_MESSAGE_INTERVAL after such an interval used to fail with no COMMAND_ACK).
        """
        ep, link = self.ep, req.link
        msg_id_f, interval_f = req.p[0], req.p[1]
        if not (math.isfinite(msg_id_f) and math.isfinite(interval_f)):
            ep.statustext(Severity.WARNING, "SET_MESSAGE_INTERVAL denied: parameters not finite", limited=True)
            return Result.DENIED
        msg_id = int(msg_id_f)
        sched = ep.schedulers[id(link)]
        if msg_id not in STREAMABLE:
            return Result.UNSUPPORTED
        if interval_f > INT32_MAX:
            ep.statustext(
                Severity.WARNING, f"SET_MESSAGE_INTERVAL denied: {interval_f:.3g} us > {INT32_MAX} us", limited=True
            )
            return Result.DENIED
        if ep.lockstep is not None and msg_id == M.MAVLINK_MSG_ID_ODOMETRY and link is ep.links[0]:
            return self._set_lockstep_tick(link, interval_f)
        sched.set_interval(msg_id, interval_f, ep.sim.t_us)
        return Result.ACCEPTED

    def _set_lockstep_tick(self, link: Link, interval_f: float) -> Result:
        """The offboard link's ODOMETRY interval in lockstep: the tick."""
        ep = self.ep
        ls = ep.lockstep
        assert ls is not None
        if interval_f < 0:
            ep.statustext(Severity.WARNING, "Lockstep: ODOMETRY paces the simulation, cannot disable", limited=True)
            return Result.DENIED
        if interval_f > MAX_LOCKSTEP_TICK_US:
            ep.statustext(Severity.WARNING, f"Lockstep: tick above {MAX_LOCKSTEP_TICK_US} us denied", limited=True)
            return Result.DENIED
        tick = round_tick(interval_f if interval_f > 0 else ls.tick_us, ep.sim.dt_us)
        ls.set_tick(tick)
        ep.schedulers[id(link)].set_interval(M.MAVLINK_MSG_ID_ODOMETRY, tick, ep.sim.t_us)
        if interval_f > 0 and tick != int(round(interval_f)):
            ep.statustext(Severity.INFO, f"Lockstep: tick {tick} us (whole physics steps)", limited=True)
        return Result.ACCEPTED

    @command(M.MAV_CMD_GET_MESSAGE_INTERVAL)
    def get_message_interval(self, req: CommandRequest) -> Result:
        msg_id = _msg_id(req.p[0])
        if msg_id not in STREAMABLE:
            return Result.UNSUPPORTED
        iv = min(self.ep.schedulers[id(req.link)].interval_us(msg_id), INT32_MAX)  # int32 (SET refuses more)
        req.link.send(M.MAVLink_message_interval_message(msg_id, iv if iv > 0 else -1))
        return Result.ACCEPTED

    @command(M.MAV_CMD_REQUEST_MESSAGE)
    def request_message(self, req: CommandRequest) -> Result:
        msg_id = _msg_id(req.p[0])
        tel = self.ep.telemetry
        if not tel.can_build(msg_id):
            return Result.UNSUPPORTED
        req.link.send(tel.build(msg_id))
        return Result.ACCEPTED

    @command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
    def request_autopilot_capabilities(self, req: CommandRequest) -> Result:
        req.link.send(self.ep.telemetry.autopilot_version())
        return Result.ACCEPTED
