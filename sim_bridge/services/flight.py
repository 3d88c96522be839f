"""Flight commands: arm and disarm, takeoff, land, reposition, flight termination, set home.

PX4 ``Commander::handle_command`` (and the navigator for takeoff, land, reposition):

==============================  ===================================================
command                         parameters, and what we refuse
==============================  ===================================================
COMPONENT_ARM_DISARM            p1 1 arm / 0 disarm, p2 21196 force
NAV_TAKEOFF                     p7 altitude AMSL (NaN: MIS_TAKEOFF_ALT);
                                beyond 100 km: DENIED
NAV_LAND                        land here
DO_REPOSITION                   lat/lon/alt (COMMAND_INT x, y, z), p2 bit 0
                                switches to Hold, p4 yaw (rad); beyond 100 km: DENIED
DO_FLIGHTTERMINATION            p1 > 0.5: motors off
DO_SET_HOME                     p1 1: here, else p5-p7 lat, lon, alt (a position off
                                the globe, or an altitude outside -1 km..20 km: DENIED)
==============================  ===================================================

COMMAND_INT carries latitude and longitude as degE7 in x, y (``INT32_MAX`` or 0: unchanged)
and takes ``MAV_FRAME_GLOBAL_RELATIVE_ALT*`` altitudes relative to home.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.modes import Result, Severity
from sim_bridge.services.base import CommandRequest, Service, command
from sim_bridge.vehicle import FORCE_MAGIC

M = mavlink2

INT32_MAX = 2**31 - 1
# Takeoff and reposition targets farther than this from the origin are refused (m).
MAX_TARGET_DISTANCE = 1.0e5


class FlightCommands(Service):
    """The vehicle's flight commands (module docstring)."""

    @command(M.MAV_CMD_COMPONENT_ARM_DISARM)
    def arm_disarm(self, req: CommandRequest) -> Result:
        p, ep = req.p, self.ep
        sim, v = ep.sim, ep.sim.vehicle
        action = int(round(p[0])) if math.isfinite(p[0]) else -1
        force = math.isfinite(p[1]) and int(round(p[1])) == FORCE_MAGIC
        if action == 1:
            was = v.armed
            r = v.request_arm(sim.t, sim.state, force)
            if r == Result.ACCEPTED and not was:
                ep.telemetry.set_home_here()  # PX4 sets home on arming
                ep.broadcast(ep.telemetry.home_position())
            return r
        if action == 0:
            return v.request_disarm(sim.t, sim.state, force)
        ep.statustext(Severity.CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}", limited=True)
        return Result.UNSUPPORTED

    @command(M.MAV_CMD_NAV_TAKEOFF)
    def takeoff(self, req: CommandRequest) -> Result:
        ep = self.ep
        alt = req.p[6]
        z = ep.telemetry.geo.alt - alt if math.isfinite(alt) else math.nan
        if math.isfinite(z) and abs(z) > MAX_TARGET_DISTANCE:
            ep.statustext(Severity.CRITICAL, "Takeoff denied: altitude out of range", limited=True)
            return Result.DENIED
        return ep.sim.vehicle.request_takeoff(ep.sim.t, ep.sim.state, z)

    @command(M.MAV_CMD_NAV_LAND)
    def land(self, req: CommandRequest) -> Result:
        sim = self.ep.sim
        return sim.vehicle.request_land(sim.t, sim.state)

    @command(M.MAV_CMD_DO_FLIGHTTERMINATION)
    def flight_termination(self, req: CommandRequest) -> Result:
        sim = self.ep.sim
        return sim.vehicle.terminate(sim.t) if req.p[0] > 0.5 else Result.ACCEPTED

    @command(M.MAV_CMD_DO_REPOSITION)
    def reposition(self, req: CommandRequest) -> Result:
        p, ep = req.p, self.ep
        lat, lon = _latlon(p, req.frame)
        target = self._global_to_local(lat, lon, p[6], req.frame)
        if np.any(np.abs(target[np.isfinite(target)]) > MAX_TARGET_DISTANCE):
            ep.statustext(Severity.CRITICAL, "Reposition denied: target out of range", limited=True)
            return Result.DENIED
        change_mode = math.isfinite(p[1]) and (int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) != 0
        yaw = p[3] if math.isfinite(p[3]) else math.nan
        return ep.sim.vehicle.request_reposition(ep.sim.t, ep.sim.state, target, yaw, change_mode)

    @command(M.MAV_CMD_DO_SET_HOME)
    def set_home(self, req: CommandRequest) -> Result:
        p, ep = req.p, self.ep
        tel = ep.telemetry
        if p[0] > 0.5:
            tel.set_home_here()
        else:
            lat, lon = _latlon(p, req.frame)
            alt = p[6]
            if not (
                math.isfinite(lat)
                and math.isfinite(lon)
                and math.isfinite(alt)
                and -90.0 <= lat <= 90.0
                and -180.0 <= lon <= 180.0
                and -1000.0 <= alt <= 20000.0
            ):
                ep.statustext(Severity.CRITICAL, "Set home rejected: position out of range", limited=True)
                return Result.DENIED
            n, e, d = tel.geo.to_local(lat, lon, p[6])
            tel.home = type(tel.home)((n, e, d), lat, lon, float(p[6]))
        ep.broadcast(tel.home_position())
        return Result.ACCEPTED

    def _global_to_local(self, lat: float, lon: float, alt: float, frame: int | None) -> np.ndarray:
        """NED (m) of a global target; NaN where the target leaves a coordinate unchanged."""
        tel = self.ep.telemetry
        geo = tel.geo
        if not (math.isfinite(lat) and math.isfinite(lon)):
            north, east = math.nan, math.nan
        else:
            north, east, _ = geo.to_local(lat, lon, geo.alt)
        if not math.isfinite(alt):
            down = math.nan
        elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            down = tel.home.local[2] - alt
        else:
            down = geo.alt - alt
        return np.array((north, east, down))


def _latlon(p: tuple[float, ...], frame: int | None) -> tuple[float, float]:
    """Latitude and longitude (deg) of p5, p6; NaN for "unchanged"."""
    if frame is not None:  # COMMAND_INT: degE7 in x, y; INT32_MAX / 0 mean "unchanged"
        lat = p[4] * 1e-7 if p[4] not in (INT32_MAX, 0.0) else math.nan
        lon = p[5] * 1e-7 if p[5] not in (INT32_MAX, 0.0) else math.nan
        return lat, lon
    return p[4], p[5]
