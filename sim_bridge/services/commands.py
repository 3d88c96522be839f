"""Command protocol: COMMAND_LONG and COMMAND_INT, one table of handlers, every command acknowledged.

PX4 ``MavlinkReceiver::handle_message_command_long`` / ``_command_int`` and
``Commander::handle_command``. Both messages put their parameters into one
:class:`~sim_bridge.services.base.CommandRequest` (COMMAND_INT: ``x``, ``y`` as the raw
integers in p5, p6 and its ``frame``) and run the handler the services registered for the
command with ``@command(M.MAV_CMD_...)`` (the table is built by the endpoint, one handler per
command). Every command addressed to us, or broadcast, is answered with COMMAND_ACK:

* a command no service registered: ``MAV_RESULT_UNSUPPORTED`` (as PX4's default branch),
  counted in ``counters.commands_unsupported``;
* a handler that raised: ``MAV_RESULT_FAILED`` (MAVLink: "valid, but execution has
  failed"), a STATUSTEXT, and the error counted and logged (``Endpoint.handler_failed``).

Commands for another system or component are counted in ``commands_other_target`` and
get no answer. Where the commands live: DO_SET_MODE :mod:`~sim_bridge.services.modes`;
arming, takeoff, land, reposition, flight termination, set home
:mod:`~sim_bridge.services.flight`; the message-interval and request commands
:mod:`~sim_bridge.services.streams`; INJECT_FAILURE :mod:`~sim_bridge.services.failure`.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.modes import Result, Severity
from sim_bridge.services.base import CommandHandler, CommandRequest, Service, handles

if TYPE_CHECKING:
    from sim_bridge.endpoint import Endpoint

M = mavlink2
log = logging.getLogger("sim_bridge.endpoint")  # one logger for the receive side (tests and users filter it)


class CommandService(Service):
    """COMMAND_LONG / COMMAND_INT and the command table (module docstring)."""

    def __init__(self, ep: Endpoint) -> None:
        super().__init__(ep)
        #: MAV_CMD -> handler; filled by the endpoint from every service's ``@command`` methods.
        self.table: dict[int, CommandHandler] = {}

    @handles(M.MAVLINK_MSG_ID_COMMAND_LONG)
    def command_long(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self.ep.for_us(msg.target_system, msg.target_component):
            self.ep.counters.commands_other_target += 1
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        result = self.run(CommandRequest(link, msg.command, p, None, msg))
        log.debug(
            "COMMAND_LONG %d %s from %d/%d on %s: %s",
            msg.command,
            p,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            link.name,
            result.name,
        )
        self.ep.ack(link, msg, msg.command, result)

    @handles(M.MAVLINK_MSG_ID_COMMAND_INT)
    def command_int(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self.ep.for_us(msg.target_system, msg.target_component):
            self.ep.counters.commands_other_target += 1
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        result = self.run(CommandRequest(link, msg.command, p, msg.frame, msg))
        log.debug(
            "COMMAND_INT %d %s frame %d from %d/%d on %s: %s",
            msg.command,
            p,
            msg.frame,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            link.name,
            result.name,
        )
        self.ep.ack(link, msg, msg.command, result)

    def run(self, req: CommandRequest) -> Result:
        """The handler's result; ``FAILED`` when it raised (the client still gets its COMMAND_ACK)."""
        ep = self.ep
        ep.counters.commands += 1
        handler = self.table.get(req.command)
        if handler is None:
            ep.counters.commands_unsupported += 1
            log.info(
                "unsupported command %d from %d/%d", req.command, req.msg.get_srcSystem(), req.msg.get_srcComponent()
            )
            return Result.UNSUPPORTED
        try:
            return handler(req)
        except Exception as err:
            ep.handler_failed(f"command {req.command}", req.link, err)
            ep.statustext(Severity.ERROR, f"Command {req.command} failed: internal error", limited=True)
            return Result.FAILED
