"""Parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET (PX4 ``mavlink_parameters.cpp``).

Each is answered with PARAM_VALUE (PARAM_SET: broadcast on every link, as PX4 announces a
change). PARAM_REQUEST_READ reads by name with index -1, or by index. INT32 values travel
bytewise in the float field (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``); a PARAM_SET
for an INT32 parameter that says ``MAV_PARAM_TYPE_REAL32`` (what pymavlink's
``param_set_send`` does by default) is read as a plain number. An unknown name gets a
STATUSTEXT ("[pm] unknown param: NAME", as PX4); a value out of range is refused with a
STATUSTEXT and the current value. The table itself (names, types, ranges) is
:mod:`sim_bridge.params`.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.modes import Severity
from sim_bridge.params import MAV_PARAM_TYPE, ParamError, decode_bytewise, encode_bytewise
from sim_bridge.services.base import Service, handles

M = mavlink2


def param_name(raw: str | bytes) -> str:
    """A ``param_id`` field as text, up to its first NUL."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


class ParamService(Service):
    """The parameter protocol (module docstring)."""

    def param_value(self, name: str) -> mavlink2.MAVLink_param_value_message:
        """PARAM_VALUE of parameter ``name`` (INT32 bytewise)."""
        table = self.ep.sim.params
        spec = table.spec(name)
        wire = encode_bytewise(table[name], spec.type)
        return M.MAVLink_param_value_message(
            name.encode(), wire, MAV_PARAM_TYPE[spec.type], len(table), table.index(name)
        )

    @handles(M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST)
    def request_list(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self.ep.for_us(msg.target_system, msg.target_component):
            return
        for name in self.ep.sim.params.names:
            link.send(self.param_value(name))

    @handles(M.MAVLINK_MSG_ID_PARAM_REQUEST_READ)
    def request_read(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        ep = self.ep
        if not ep.for_us(msg.target_system, msg.target_component):
            return
        table = ep.sim.params
        if msg.param_index >= 0:
            name = table.name_at(int(msg.param_index))
            if name is None:
                ep.counters.params_unknown += 1
                ep.statustext(Severity.INFO, f"[pm] unknown param index: {msg.param_index}", limited=True)
                return
        else:
            name = param_name(msg.param_id)
            if name not in table:
                ep.counters.params_unknown += 1
                ep.statustext(Severity.INFO, f"[pm] unknown param: {name}", limited=True)
                return
        link.send(self.param_value(name))

    @handles(M.MAVLINK_MSG_ID_PARAM_SET)
    def set(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        ep = self.ep
        if not ep.for_us(msg.target_system, msg.target_component):
            return
        table = ep.sim.params
        name = param_name(msg.param_id)
        if name not in table:
            ep.counters.params_unknown += 1
            ep.statustext(Severity.INFO, f"[pm] unknown param: {name}", limited=True)
            return
        spec = table.spec(name)
        if spec.type == "INT32" and msg.param_type == MAV_PARAM_TYPE["REAL32"]:
            value = float(msg.param_value)  # a sender that casts (pymavlink's default)
        else:
            value = decode_bytewise(float(msg.param_value), spec.type)
        try:
            table.set(name, value)
            ep.counters.params_set += 1
        except ParamError as err:
            ep.counters.params_rejected += 1
            ep.statustext(Severity.WARNING, f"[pm] {err}", limited=True)
            link.send(self.param_value(name))
            return
        ep.broadcast(self.param_value(name))
