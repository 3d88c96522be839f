"""What every microservice of the vehicle is made of: the base class and its two registrations.

A service is a class whose methods say what they answer:

* ``@handles(M.MAVLINK_MSG_ID_X, ...)``: the method ``(msg, link) -> None`` handles every
  received message of these ids (the endpoint's router table is built from these marks);
* ``@command(M.MAV_CMD_X, ...)``: the method ``(req) -> Result`` runs these commands,
  whichever message carried them (COMMAND_LONG, COMMAND_INT, or SET_MODE as DO_SET_MODE);
  :class:`~sim_bridge.services.commands.CommandService` acknowledges it.

A message id or a command registered twice is an error when the endpoint is built: each
has one handler.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.modes import Result

if TYPE_CHECKING:
    from sim_bridge.endpoint import Endpoint

MessageHandler = Callable[[mavlink2.MAVLink_message, Link], None]
CommandHandler = Callable[["CommandRequest"], Result]
F = TypeVar("F", bound=Callable[..., Any])

_MESSAGES = "_mavlink_messages"
_COMMANDS = "_mavlink_commands"


def handles(*msg_ids: int) -> Callable[[F], F]:
    """Mark a :class:`Service` method as the handler of messages with these ids (pymavlink's
    ``MAVLINK_MSG_ID_*``)."""

    def mark(fn: F) -> F:
        setattr(fn, _MESSAGES, getattr(fn, _MESSAGES, ()) + tuple(int(i) for i in msg_ids))
        return fn

    return mark


def command(*commands: int) -> Callable[[F], F]:
    """Mark a :class:`Service` method as the handler of these commands (pymavlink's ``MAV_CMD_*``)."""

    def mark(fn: F) -> F:
        setattr(fn, _COMMANDS, getattr(fn, _COMMANDS, ()) + tuple(int(c) for c in commands))
        return fn

    return mark


@dataclass(frozen=True)
class CommandRequest:
    """One command as the handlers see it, whichever message carried it.

    Attributes:
        link: the link it came on (the ACK goes back there).
        command: ``MAV_CMD`` number.
        p: param1..param7 as floats (COMMAND_INT: x, y as the raw integers, z as sent).
        frame: COMMAND_INT's ``MAV_FRAME``; None for COMMAND_LONG (and SET_MODE).
        msg: the message itself (sender ids for logs).
    """

    link: Link
    command: int
    p: tuple[float, ...]
    frame: int | None
    msg: mavlink2.MAVLink_message


class Service:
    """One MAVLink microservice of the vehicle; its replies and counters go through ``ep``.

    Args:
        ep: the endpoint (simulation, telemetry, links, STATUSTEXT, counters).
    """

    def __init__(self, ep: Endpoint) -> None:
        self.ep = ep

    def message_handlers(self) -> Iterator[tuple[int, MessageHandler]]:
        """``(message id, bound handler)`` for every ``@handles`` method."""
        for fn, ids in self._marked(_MESSAGES):
            for msg_id in ids:
                yield msg_id, fn

    def command_handlers(self) -> Iterator[tuple[int, CommandHandler]]:
        """``(MAV_CMD, bound handler)`` for every ``@command`` method."""
        for fn, cmds in self._marked(_COMMANDS):
            for cmd in cmds:
                yield cmd, fn

    def _marked(self, attr: str) -> Iterator[tuple[Any, tuple[int, ...]]]:
        for name in dir(type(self)):
            ids = getattr(getattr(type(self), name, None), attr, None)
            if ids:
                yield getattr(self, name), ids
