"""Mission protocol (PX4 ``MavlinkMissionManager``): for now, the vehicle holds no missions.

MISSION_REQUEST_LIST addressed to us is answered MISSION_COUNT 0 for the mission type
asked (``mission_type``, MAVLink 2 extension; 0 = ``MAV_MISSION_TYPE_MISSION`` when
absent), so that a ground station's mission download ends at once. Uploads, geofence and
rally points are the next issues' work; they belong in this module.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.services.base import Service, handles

M = mavlink2


class MissionService(Service):
    """The mission protocol stub (module docstring)."""

    @handles(M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST)
    def request_list(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self.ep.for_us(msg.target_system, msg.target_component):
            return
        mission_type = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        link.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0, mission_type))
