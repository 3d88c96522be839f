"""MAVLink endpoint: turns received messages into vehicle calls and answers them (PX4 ``MavlinkReceiver``).

Everything MAVLink-specific on the receive side lives here: target checks,
type masks, frames, MAVLink units, the command, parameter and stream-rate
protocols and COMMAND_ACK. The vehicle logic it drives (:mod:`sim_bridge.vehicle`)
never sees a message.

Commands (COMMAND_LONG and COMMAND_INT alike; every one addressed to us, or
broadcast, is acknowledged; one we do not implement gets
``MAV_RESULT_UNSUPPORTED``, as PX4's ``Commander::handle_command`` default):

======  ==============================  =============================================
id      command                         behaviour
======  ==============================  =============================================
176     DO_SET_MODE                     p1 base mode (bit 0: custom), p2 main, p3 sub
400     COMPONENT_ARM_DISARM            p1 1 arm / 0 disarm, p2 21196 force
22      NAV_TAKEOFF                     p7 altitude AMSL (NaN: MIS_TAKEOFF_ALT);
                                        beyond 100 km: DENIED
21      NAV_LAND                        land here
192     DO_REPOSITION                   lat/lon/alt (COMMAND_INT x, y, z), p2 bit 0
                                        switches to Hold, p4 yaw (rad); beyond
                                        100 km: DENIED
185     DO_FLIGHTTERMINATION            p1 > 0.5: motors off
179     DO_SET_HOME                     p1 1: here, else p5-p7 lat, lon, alt (a
                                        position off the globe, or an altitude outside
                                        -1 km..20 km: DENIED)
511     SET_MESSAGE_INTERVAL            p1 message id, p2 interval us (-1 off, 0 default);
                                        not finite or above 2^31-1 us: DENIED; in
                                        lockstep an ODOMETRY tick above 1 s: DENIED
510     GET_MESSAGE_INTERVAL            answers MESSAGE_INTERVAL
512     REQUEST_MESSAGE                 p1 message id (AUTOPILOT_VERSION, HOME_POSITION
                                        and every stream)
520     REQUEST_AUTOPILOT_CAPABILITIES  AUTOPILOT_VERSION
420     INJECT_FAILURE                  p1 unit (101 motor only), p2 type (0 ok =
                                        repair, 1 off = stuck at 0, 2 stuck = held
                                        at its command; ours: p4 in (0, 1] holds it
                                        at p4, so p4 = 1 is stuck at full), p3
                                        instance (1..n, 0 all); needs
                                        SYS_FAILURE_EN = 1 (else DENIED, as PX4)
======  ==============================  =============================================

SET_MODE (11) is handled as DO_SET_MODE and acknowledged as command 176, as PX4
does (it republishes it as a ``vehicle_command``).

Set-points (only from messages addressed to us or broadcast; others are
counted in ``setpoints_other_target`` and ignored, PX4 ``MavlinkReceiver``):

* SET_ATTITUDE_TARGET, as PX4 ``handle_message_set_attitude_target`` reads the
  type mask: attitude unless bit 128 (then body rates unless bit 1 or 2),
  bit 4 ignores the yaw rate (with an attitude it is the yaw feed-forward),
  bit 64 ignores thrust, bit 32 takes ``-thrust_body[2]`` from the MAVLink 2
  extension (parsed from the raw payload: pymavlink's common.xml lacks it).
  Thrust is normalized [0, 1] along body -z. With thrust ignored we keep the
  last valid thrust (PX4 v1.14 sends 0).
* SET_POSITION_TARGET_LOCAL_NED: position / velocity / acceleration by the
  type mask (bits 1-4 position, 8-32 velocity, 64-256 acceleration, 1024 yaw,
  2048 yaw rate ignored), frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and
  BODY_OFFSET_NED (offsets from the current position, body frames rotated by
  the current heading).
* SET_ACTUATOR_CONTROL_TARGET group 0 and HIL_ACTUATOR_CONTROLS: ``controls[0..n-1]``
  are rotor commands ``u`` in [0, 1] -- our documented extension (PX4 v1.14+
  has no MAVLink path for motor commands; MAVSDK ``Offboard.set_actuator_control``
  sends exactly this message).

Parameters (PX4 ``mavlink_parameters.cpp``): PARAM_REQUEST_LIST, PARAM_REQUEST_READ
(by name with index -1, or by index) and PARAM_SET answer PARAM_VALUE; INT32
values travel bytewise in the float field. A PARAM_SET for an INT32 parameter
that says ``MAV_PARAM_TYPE_REAL32`` (what pymavlink's ``param_set_send`` does
by default) is read as a plain number. An unknown name gets a STATUSTEXT
("[pm] unknown param: NAME", as PX4).

Also: TIMESYNC requests (``tc1 == 0``) are answered with simulated time in ns;
PING requests are returned to their sender (PX4 ``handle_message_ping``);
MISSION_REQUEST_LIST gets MISSION_COUNT 0 (no missions here).

Bad input (docs/reliability.md, Vehicle S2, S3): a command whose handling raises is
answered ``MAV_RESULT_FAILED`` (any other message: dropped), counted in
``counters.handler_errors`` (SYS_STATUS ``errors_count4``) and logged with its
traceback once, then one line per ``HANDLER_ERROR_LOG_PERIOD``. The STATUSTEXTs that
answer input a client can repeat at will (refusals, unknown parameters) share one
rate limit (:class:`~sim_bridge.notices.NoticeLimiter`, ``REFUSAL_NOTICE_BURST`` per
``REFUSAL_NOTICE_PERIOD`` of wall time); the first one after held-back ones says
``(+N suppressed)``. ``SIM_LS_DELAY`` (lockstep) hands set-points to the vehicle
that many ticks late (:meth:`Endpoint.release_delayed`).
"""

from __future__ import annotations

import logging
import math
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.lockstep import LockstepCoordinator, round_tick
from sim_bridge.modes import MODE_FLAG_CUSTOM_MODE_ENABLED, Mode, Result, Severity
from sim_bridge.navigator import yaw_of
from sim_bridge.notices import NoticeLimiter
from sim_bridge.params import MAV_PARAM_TYPE, ParamError, decode_bytewise, encode_bytewise
from sim_bridge.setpoints import AttitudeSetpoint, MotorSetpoint, PositionSetpoint, RateSetpoint, Setpoint
from sim_bridge.sim import MotorFault, Simulation
from sim_bridge.telemetry import STREAMABLE, StreamScheduler, TelemetryEncoder, statustext_messages
from sim_bridge.vehicle import FORCE_MAGIC

M = mavlink2
log = logging.getLogger(__name__)

INT32_MAX = 2**31 - 1
# Refused commands and parameters: at most this many STATUSTEXTs per period of wall time
# (docs/reliability.md S3); a text after some were held back names their number.
REFUSAL_NOTICE_PERIOD = 1.0  # s
REFUSAL_NOTICE_BURST = 5
# A handler that raised: logged with its traceback the first time, then one line per period.
HANDLER_ERROR_LOG_PERIOD = 10.0  # s, wall clock
# Longest lockstep tick a client may ask for (us): one set-point steps a whole tick inside
# its handler, so a tick of minutes would stall the vehicle (no heartbeats) that long.
MAX_LOCKSTEP_TICK_US = 1_000_000
# Takeoff and reposition targets farther than this from the origin are refused (m).
MAX_TARGET_DISTANCE = 1.0e5

# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK).
ATT_IGNORE_ROLL_RATE = 1
ATT_IGNORE_PITCH_RATE = 2
ATT_IGNORE_YAW_RATE = 4
ATT_THRUST_BODY_SET = 32
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128
# SET_ATTITUDE_TARGET payload: 39 bytes, then the thrust_body[3] extension (3 floats).
_ATT_BASE_LEN = 39
# POSITION_TARGET_TYPEMASK bits.
POS_IGNORE = (1, 2, 4)
VEL_IGNORE = (8, 16, 32)
ACC_IGNORE = (64, 128, 256)
POS_FORCE_SET = 512
POS_IGNORE_YAW = 1024
POS_IGNORE_YAW_RATE = 2048

_POS_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)


@dataclass
class EndpointCounters:
    """What the endpoint did with what it received."""

    commands: int = 0
    commands_unsupported: int = 0
    commands_other_target: int = 0
    setpoints: int = 0
    setpoints_other_target: int = 0
    setpoints_unsupported: int = 0
    params_set: int = 0
    params_rejected: int = 0
    params_unknown: int = 0
    statustexts: int = 0
    statustexts_suppressed: int = 0
    handler_errors: int = 0


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


class Endpoint:
    """Receive-side protocol handling of one vehicle over its links (module docstring).

    Args:
        sim: the simulation (vehicle logic, state, parameters).
        telemetry: message builder (also for replies).
        links: the vehicle's links; ``links[0]`` is the offboard-API link.
        schedulers: one :class:`StreamScheduler` per link, same order.
        sysid, compid: own ids.
        lockstep: the lockstep coordinator, or None in real time.
        on_tick: called when a stamped set-point releases the lockstep tick.
        wall: monotonic clock (s), for the lockstep timeout.
    """

    def __init__(
        self,
        sim: Simulation,
        telemetry: TelemetryEncoder,
        links: list[Link],
        schedulers: list[StreamScheduler],
        sysid: int,
        compid: int = 1,
        lockstep: LockstepCoordinator | None = None,
        on_tick: Callable[[], None] | None = None,
        wall: Callable[[], float] | None = None,
    ) -> None:
        self.sim = sim
        self.telemetry = telemetry
        self.links = links
        self.schedulers = dict(zip((id(lk) for lk in links), schedulers))
        self.sysid = sysid
        self.compid = compid
        self.lockstep = lockstep
        self.on_tick = on_tick
        self.wall = wall or time.monotonic
        self.counters = EndpointCounters()
        # Called with (severity, text) for every STATUSTEXT sent, so that the
        # vehicle's recording holds all of them (notices, lockstep, signing, params).
        self.on_statustext: Callable[[int, str], None] | None = None
        self._statustext_id = 0
        self._refusals = NoticeLimiter(REFUSAL_NOTICE_PERIOD, REFUSAL_NOTICE_BURST)
        self._handler_error_log = NoticeLimiter(HANDLER_ERROR_LOG_PERIOD)
        self._last_thrust: float | None = None
        self._delayed: deque[tuple[int, Setpoint | str]] = deque()  # (lockstep tick due, set-point)
        self._handlers: dict[str, Callable[[mavlink2.MAVLink_message, Link], None]] = {
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "SET_MODE": self._set_mode,
            "SET_ATTITUDE_TARGET": self._set_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._set_position_target_local_ned,
            "SET_ACTUATOR_CONTROL_TARGET": self._set_actuator_control_target,
            "HIL_ACTUATOR_CONTROLS": self._hil_actuator_controls,
            "PARAM_REQUEST_LIST": self._param_request_list,
            "PARAM_REQUEST_READ": self._param_request_read,
            "PARAM_SET": self._param_set,
            "TIMESYNC": self._timesync,
            "MISSION_REQUEST_LIST": self._mission_request_list,
            "PING": self._ping,
        }

    # -- plumbing -------------------------------------------------------------------------

    def handle(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """Dispatch one received message; never raises (a handler error is counted and logged)."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            if msg.get_type() not in ("HEARTBEAT", "COMMAND_ACK"):
                log.debug("ignored %s from %d/%d", msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent())
            return
        try:
            handler(msg, link)
        except Exception as err:  # content a handler cannot use, or a bug: the vehicle keeps running
            self._handler_failed(msg.get_type(), link, err)

    def _handler_failed(self, what: str, link: Link, err: BaseException) -> None:
        """Count a handler that raised; log its traceback once, then a count per HANDLER_ERROR_LOG_PERIOD."""
        c = self.counters
        c.handler_errors += 1
        held = self._handler_error_log.admit(self.wall())
        if held is None:
            return
        if c.handler_errors == 1:
            log.error("handling %s from the %s link failed", what, link.name, exc_info=err)
        else:
            log.error(
                "handling %s from the %s link failed: %s: %s (%d handler errors so far)",
                what,
                link.name,
                type(err).__name__,
                err,
                c.handler_errors,
            )

    def broadcast(self, msg: mavlink2.MAVLink_message) -> None:
        """Send ``msg`` on every link."""
        for lk in self.links:
            lk.send(msg)

    def statustext(self, severity: int, text: str, limited: bool = False) -> None:
        """STATUSTEXT on every link (chunked beyond 50 characters).

        ``limited``: an answer to input a client can repeat at will (why it was refused,
        mostly); such texts share one rate limit (``REFUSAL_NOTICE_BURST`` per
        ``REFUSAL_NOTICE_PERIOD`` of wall time); the first one let through after some were
        held back ends with ``(+N suppressed)``.
        """
        if limited:
            annotated = self._refusals.annotate(text, self.wall())
            if annotated is None:
                self.counters.statustexts_suppressed += 1
                return
            text = annotated
        self._statustext_id = self._statustext_id % 65535 + 1
        for m in statustext_messages(int(severity), text, self._statustext_id):
            self.broadcast(m)
        self.counters.statustexts += 1
        log.info("STATUSTEXT %s: %s", Severity(int(severity)).name, text)
        if self.on_statustext is not None:
            self.on_statustext(int(severity), text)

    def flush_notices(self) -> list[tuple[Severity, str]]:
        """Send the vehicle's pending notices; returns them as ``(severity, text)``."""
        out = []
        for n in self.sim.vehicle.drain_notices():
            self.statustext(int(n.severity), n.text, limited=n.limited)
            out.append((n.severity, n.text))
        return out

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.sysid):
            return False
        return target_component is None or target_component in (0, self.compid)

    def _ack(self, link: Link, msg: mavlink2.MAVLink_message, command: int, result: Result | int) -> None:
        link.send(
            M.MAVLink_command_ack_message(command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    # -- commands -------------------------------------------------------------------------

    def _command_long(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters.commands_other_target += 1
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        result = self._run_command(link, msg.command, p, None, msg)
        log.debug(
            "COMMAND_LONG %d %s from %d/%d on %s: %s",
            msg.command,
            p,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            link.name,
            result.name,
        )
        self._ack(link, msg, msg.command, result)

    def _command_int(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters.commands_other_target += 1
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        result = self._run_command(link, msg.command, p, msg.frame, msg)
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
        self._ack(link, msg, msg.command, result)

    def _set_mode(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """SET_MODE: PX4 handles it as DO_SET_MODE (``handle_message_set_mode``)."""
        if not self._for_us(msg.target_system):
            self.counters.commands_other_target += 1
            return
        main = (msg.custom_mode >> 16) & 0xFF
        sub = (msg.custom_mode >> 24) & 0xFF
        p = (float(msg.base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0)
        result = self._run_command(link, M.MAV_CMD_DO_SET_MODE, p, None, msg)
        self._ack(link, msg, M.MAV_CMD_DO_SET_MODE, result)

    def _run_command(
        self, link: Link, command: int, p: tuple[float, ...], frame: int | None, msg: mavlink2.MAVLink_message
    ) -> Result:
        """:meth:`_command`, but a command whose handling raised is answered ``MAV_RESULT_FAILED``
        (MAVLink: "valid, but execution has failed"), so the client gets its COMMAND_ACK."""
        try:
            return self._command(link, command, p, frame, msg)
        except Exception as err:
            self._handler_failed(f"command {command}", link, err)
            self.statustext(Severity.ERROR, f"Command {command} failed: internal error", limited=True)
            return Result.FAILED

    def _command(
        self, link: Link, command: int, p: tuple[float, ...], frame: int | None, msg: mavlink2.MAVLink_message
    ) -> Result:
        self.counters.commands += 1
        sim, v = self.sim, self.sim.vehicle
        t, state = sim.t, sim.state
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._do_set_mode(p)
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            action = int(round(p[0])) if math.isfinite(p[0]) else -1
            force = math.isfinite(p[1]) and int(round(p[1])) == FORCE_MAGIC
            if action == 1:
                was = v.armed
                r = v.request_arm(t, state, force)
                if r == Result.ACCEPTED and not was:
                    self.telemetry.set_home_here()  # PX4 sets home on arming
                    self.broadcast(self.telemetry.home_position())
                return r
            if action == 0:
                return v.request_disarm(t, state, force)
            self.statustext(Severity.CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}", limited=True)
            return Result.UNSUPPORTED
        if command == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            z = self.telemetry.geo.alt - alt if math.isfinite(alt) else math.nan
            if math.isfinite(z) and abs(z) > MAX_TARGET_DISTANCE:
                self.statustext(Severity.CRITICAL, "Takeoff denied: altitude out of range", limited=True)
                return Result.DENIED
            return v.request_takeoff(t, state, z)
        if command == M.MAV_CMD_NAV_LAND:
            return v.request_land(t, state)
        if command == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, frame)
        if command == M.MAV_CMD_DO_FLIGHTTERMINATION:
            return v.terminate(t) if p[0] > 0.5 else Result.ACCEPTED
        if command == M.MAV_CMD_DO_SET_HOME:
            return self._set_home(p, frame)
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_message_interval(link, p[0], p[1])
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0]) if math.isfinite(p[0]) else -1
            sched = self.schedulers[id(link)]
            if msg_id not in STREAMABLE:
                return Result.UNSUPPORTED
            iv = min(sched.interval_us(msg_id), INT32_MAX)  # interval_us is int32 (SET refuses more)
            link.send(M.MAVLink_message_interval_message(msg_id, iv if iv > 0 else -1))
            return Result.ACCEPTED
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0]) if math.isfinite(p[0]) else -1
            if not self.telemetry.can_build(msg_id):
                return Result.UNSUPPORTED
            link.send(self.telemetry.build(msg_id))
            return Result.ACCEPTED
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            link.send(self.telemetry.autopilot_version())
            return Result.ACCEPTED
        if command == M.MAV_CMD_INJECT_FAILURE:
            return self._inject_failure(p)
        self.counters.commands_unsupported += 1
        log.info("unsupported command %d from %d/%d", command, msg.get_srcSystem(), msg.get_srcComponent())
        return Result.UNSUPPORTED

    def _inject_failure(self, p: tuple[float, ...]) -> Result:
        """MAV_CMD_INJECT_FAILURE for motors (module docstring table)."""
        sim = self.sim
        if not all(math.isfinite(x) for x in p[:3]) or int(p[0]) != M.FAILURE_UNIT_SYSTEM_MOTOR:
            return Result.UNSUPPORTED
        if int(sim.params["SYS_FAILURE_EN"]) != 1:
            self.statustext(Severity.WARNING, "Failure injection disabled (SYS_FAILURE_EN = 0)", limited=True)
            return Result.DENIED
        kind_code, instance, n = int(p[1]), int(p[2]), sim.airframe.n_rotors
        if kind_code not in (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK):
            return Result.UNSUPPORTED
        if not 0 <= instance <= n:
            self.statustext(Severity.WARNING, f"Failure injection: no motor {instance} (1..{n}, 0 all)", limited=True)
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
            self.statustext(Severity.WARNING, f"Failure injection refused: {err}", limited=True)
            return Result.DENIED
        return Result.ACCEPTED

    def _do_set_mode(self, p: tuple[float, ...]) -> Result:
        """PX4 Commander ``VEHICLE_CMD_DO_SET_MODE``."""
        v, sim = self.sim.vehicle, self.sim
        if not all(math.isfinite(x) for x in p[:3]):
            return v.request_mode(sim.t, sim.state, None, "(non-finite parameters)")
        base = int(p[0]) & 0xFF
        if base & MODE_FLAG_CUSTOM_MODE_ENABLED:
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

    def _global_to_local(self, lat: float, lon: float, alt: float, frame: int | None) -> np.ndarray:
        """NED (m) of a global target; NaN where the target leaves a coordinate unchanged."""
        geo = self.telemetry.geo
        if not (math.isfinite(lat) and math.isfinite(lon)):
            north, east = math.nan, math.nan
        else:
            north, east, _ = geo.to_local(lat, lon, geo.alt)
        if not math.isfinite(alt):
            down = math.nan
        elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            down = self.telemetry.home.local[2] - alt
        else:
            down = geo.alt - alt
        return np.array((north, east, down))

    def _latlon(self, p: tuple[float, ...], frame: int | None) -> tuple[float, float]:
        if frame is not None:  # COMMAND_INT: degE7 in x, y; INT32_MAX / 0 mean "unchanged"
            lat = p[4] * 1e-7 if p[4] not in (INT32_MAX, 0.0) else math.nan
            lon = p[5] * 1e-7 if p[5] not in (INT32_MAX, 0.0) else math.nan
            return lat, lon
        return p[4], p[5]

    def _reposition(self, p: tuple[float, ...], frame: int | None) -> Result:
        lat, lon = self._latlon(p, frame)
        target = self._global_to_local(lat, lon, p[6], frame)
        if np.any(np.abs(target[np.isfinite(target)]) > MAX_TARGET_DISTANCE):
            self.statustext(Severity.CRITICAL, "Reposition denied: target out of range", limited=True)
            return Result.DENIED
        change_mode = math.isfinite(p[1]) and (int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) != 0
        yaw = p[3] if math.isfinite(p[3]) else math.nan
        return self.sim.vehicle.request_reposition(self.sim.t, self.sim.state, target, yaw, change_mode)

    def _set_home(self, p: tuple[float, ...], frame: int | None) -> Result:
        tel = self.telemetry
        if p[0] > 0.5:
            tel.set_home_here()
        else:
            lat, lon = self._latlon(p, frame)
            alt = p[6]
            if not (
                math.isfinite(lat)
                and math.isfinite(lon)
                and math.isfinite(alt)
                and -90.0 <= lat <= 90.0
                and -180.0 <= lon <= 180.0
                and -1000.0 <= alt <= 20000.0
            ):
                self.statustext(Severity.CRITICAL, "Set home rejected: position out of range", limited=True)
                return Result.DENIED
            n, e, d = tel.geo.to_local(lat, lon, p[6])
            tel.home = type(tel.home)((n, e, d), lat, lon, float(p[6]))
        self.broadcast(tel.home_position())
        return Result.ACCEPTED

    def _set_message_interval(self, link: Link, msg_id_f: float, interval_f: float) -> Result:
        """MAV_CMD_SET_MESSAGE_INTERVAL: p2 the interval (us), -1 (any negative, as PX4) off, 0 default.

        PX4 (``MavlinkReceiver::set_message_interval``) turns the float interval into a rate
        and answers FAILED only for a stream it does not have; it does not check the range
        (a huge interval overflows its int conversion in ``Mavlink::configure_stream``).
        Ours refuses, with DENIED (MAV_RESULT: "invalid parameters"), an interval that is not
        finite or that MESSAGE_INTERVAL.interval_us (int32) could not report: above 2^31-1 us
        (S2: GET_MESSAGE_INTERVAL after such an interval used to fail with no COMMAND_ACK).
        """
        if not (math.isfinite(msg_id_f) and math.isfinite(interval_f)):
            self.statustext(Severity.WARNING, "SET_MESSAGE_INTERVAL denied: parameters not finite", limited=True)
            return Result.DENIED
        msg_id = int(msg_id_f)
        sched = self.schedulers[id(link)]
        if msg_id not in STREAMABLE:
            return Result.UNSUPPORTED
        if interval_f > INT32_MAX:
            self.statustext(
                Severity.WARNING, f"SET_MESSAGE_INTERVAL denied: {interval_f:.3g} us > {INT32_MAX} us", limited=True
            )
            return Result.DENIED
        ls = self.lockstep
        if ls is not None and msg_id == M.MAVLINK_MSG_ID_ODOMETRY and link is self.links[0]:
            if interval_f < 0:
                self.statustext(
                    Severity.WARNING, "Lockstep: ODOMETRY paces the simulation, cannot disable", limited=True
                )
                return Result.DENIED
            if interval_f > MAX_LOCKSTEP_TICK_US:
                self.statustext(
                    Severity.WARNING, f"Lockstep: tick above {MAX_LOCKSTEP_TICK_US} us denied", limited=True
                )
                return Result.DENIED
            tick = round_tick(interval_f if interval_f > 0 else ls.tick_us, self.sim.dt_us)
            ls.set_tick(tick)
            sched.set_interval(msg_id, tick, self.sim.t_us)
            if interval_f > 0 and tick != int(round(interval_f)):
                self.statustext(Severity.INFO, f"Lockstep: tick {tick} us (whole physics steps)", limited=True)
            return Result.ACCEPTED
        sched.set_interval(msg_id, interval_f, self.sim.t_us)
        return Result.ACCEPTED

    # -- set-points -------------------------------------------------------------------------

    def _offboard(self, sp: Setpoint | str, stamp_us: int | None, stamp_ms: int | None) -> None:
        """Hand a set-point (or the reason it is unusable) to the vehicle, then let the
        lockstep decide whether to step: a stamped set-point releases its tick even when
        the vehicle rejects it (the last valid one keeps flying)."""
        self.counters.setpoints += 1
        ls = self.lockstep
        delay = int(self.sim.params["SIM_LS_DELAY"]) if ls is not None else 0
        if delay > 0:
            assert ls is not None
            self._delayed.append((ls.ticks + delay, sp))
        else:
            self.release_delayed(everything=True)  # SIM_LS_DELAY just set to 0: keep the order
            self._apply_setpoint(sp)
        if ls is not None and self.on_tick is not None:
            if ls.on_setpoint(stamp_us, stamp_ms, self.wall()):
                self.on_tick()

    def _apply_setpoint(self, sp: Setpoint | str) -> None:
        if isinstance(sp, str):
            self.sim.vehicle.reject_setpoint(self.sim.t, sp)
        else:
            self.sim.vehicle.offboard_setpoint(self.sim.t, sp)

    def release_delayed(self, everything: bool = False) -> None:
        """Lockstep with ``SIM_LS_DELAY = N``: hand the vehicle the set-points that arrived N ticks
        ago (the server calls this before it steps a tick), or all that wait (``everything``)."""
        q = self._delayed
        if not q:
            return
        ticks = self.lockstep.ticks if self.lockstep is not None else 0
        while q and (everything or q[0][0] <= ticks):
            self._apply_setpoint(q.popleft()[1])

    def _set_attitude_target(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters.setpoints_other_target += 1
            return
        mask = int(msg.type_mask)
        attitude = not (mask & ATT_IGNORE_ATTITUDE)
        rates = not (mask & ATT_IGNORE_ROLL_RATE) and not (mask & ATT_IGNORE_PITCH_RATE)
        if mask & ATT_THRUST_BODY_SET:
            thrust = -self._thrust_body(msg)[2]
        elif not mask & ATT_IGNORE_THRUST:
            thrust = float(msg.thrust)
        else:
            thrust = self._last_thrust if self._last_thrust is not None else math.nan
        yaw_rate = math.nan if mask & ATT_IGNORE_YAW_RATE else float(msg.body_yaw_rate)
        if attitude:
            sp: Setpoint = AttitudeSetpoint(np.array(msg.q, dtype=float), thrust, yaw_rate)
        elif rates:
            yr = 0.0 if math.isnan(yaw_rate) else yaw_rate
            sp = RateSetpoint(np.array((msg.body_roll_rate, msg.body_pitch_rate, yr), dtype=float), thrust)
        else:
            # PX4 publishes nothing for a mask that ignores both; count it.
            self.counters.setpoints_unsupported += 1
            self._offboard("attitude setpoint: type_mask ignores attitude and rates", None, int(msg.time_boot_ms))
            return
        if math.isfinite(thrust) and 0.0 <= thrust <= 1.0:
            self._last_thrust = thrust
        self._offboard(sp, None, int(msg.time_boot_ms))

    @staticmethod
    def _thrust_body(msg: mavlink2.MAVLink_message) -> tuple[float, float, float]:
        """SET_ATTITUDE_TARGET.thrust_body (MAVLink 2 extension, zero-padded as MAVLink 2 truncates)."""
        buf = bytes(msg.get_msgbuf())
        header = msg.get_header()
        payload = buf[10 : 10 + header.mlen] if buf[:1] == b"\xfd" else b""
        ext = (payload[_ATT_BASE_LEN : _ATT_BASE_LEN + 12] + b"\x00" * 12)[:12]
        return struct.unpack("<fff", ext)

    def _set_position_target_local_ned(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters.setpoints_other_target += 1
            return
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        nan = math.nan
        if frame not in _POS_FRAMES or mask & POS_FORCE_SET:
            self.counters.setpoints_unsupported += 1
            why = f"frame {frame} not supported" if frame not in _POS_FRAMES else "force setpoints not supported"
            self._offboard(f"position setpoint: {why}", None, int(msg.time_boot_ms))
            return
        pos = np.array([nan if mask & b else v for b, v in zip(POS_IGNORE, (msg.x, msg.y, msg.z))], dtype=float)
        vel = np.array([nan if mask & b else v for b, v in zip(VEL_IGNORE, (msg.vx, msg.vy, msg.vz))], dtype=float)
        acc = np.array([nan if mask & b else v for b, v in zip(ACC_IGNORE, (msg.afx, msg.afy, msg.afz))], dtype=float)
        state = self.sim.state
        if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            rz = _rz(yaw_of(state))
            pos, vel, acc = (np.where(np.isfinite(a), rz @ np.nan_to_num(a), nan) for a in (pos, vel, acc))
        if frame != M.MAV_FRAME_LOCAL_NED:
            pos = pos + state.position
        yaw = nan if mask & POS_IGNORE_YAW else float(msg.yaw)
        yaw_rate = nan if mask & POS_IGNORE_YAW_RATE else float(msg.yaw_rate)
        sp = PositionSetpoint(position=pos, velocity=vel, acceleration=acc, yaw=yaw, yaw_rate=yaw_rate)
        self._offboard(sp, None, int(msg.time_boot_ms))

    def _set_actuator_control_target(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters.setpoints_other_target += 1
            return
        if msg.group_mlx != 0:
            self.counters.setpoints_unsupported += 1
            return
        n = self.sim.airframe.n_rotors
        self._offboard(MotorSetpoint(np.array(msg.controls[:n], dtype=float)), int(msg.time_usec), None)

    def _hil_actuator_controls(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        n = self.sim.airframe.n_rotors
        self._offboard(MotorSetpoint(np.array(msg.controls[:n], dtype=float)), int(msg.time_usec), None)

    # -- parameters ---------------------------------------------------------------------------

    def _param_value(self, name: str) -> mavlink2.MAVLink_param_value_message:
        table = self.sim.params
        spec = table.spec(name)
        wire = encode_bytewise(table[name], spec.type)
        return M.MAVLink_param_value_message(
            name.encode(), wire, MAV_PARAM_TYPE[spec.type], len(table), table.index(name)
        )

    def _param_request_list(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        for name in self.sim.params.names:
            link.send(self._param_value(name))

    @staticmethod
    def _param_name(raw: str | bytes) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return raw.split("\x00", 1)[0]

    def _param_request_read(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        table = self.sim.params
        if msg.param_index >= 0:
            name = table.name_at(int(msg.param_index))
            if name is None:
                self.counters.params_unknown += 1
                self.statustext(Severity.INFO, f"[pm] unknown param index: {msg.param_index}", limited=True)
                return
        else:
            name = self._param_name(msg.param_id)
            if name not in table:
                self.counters.params_unknown += 1
                self.statustext(Severity.INFO, f"[pm] unknown param: {name}", limited=True)
                return
        link.send(self._param_value(name))

    def _param_set(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        table = self.sim.params
        name = self._param_name(msg.param_id)
        if name not in table:
            self.counters.params_unknown += 1
            self.statustext(Severity.INFO, f"[pm] unknown param: {name}", limited=True)
            return
        spec = table.spec(name)
        if spec.type == "INT32" and msg.param_type == MAV_PARAM_TYPE["REAL32"]:
            value = float(msg.param_value)  # a sender that casts (pymavlink's default)
        else:
            value = decode_bytewise(float(msg.param_value), spec.type)
        try:
            table.set(name, value)
            self.counters.params_set += 1
        except ParamError as err:
            self.counters.params_rejected += 1
            self.statustext(Severity.WARNING, f"[pm] {err}", limited=True)
            link.send(self._param_value(name))
            return
        self.broadcast(self._param_value(name))

    # -- misc -------------------------------------------------------------------------------

    def _timesync(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``MavlinkTimesync``: answer requests (tc1 == 0) with our time in ns."""
        if msg.tc1 == 0:
            link.send(M.MAVLink_timesync_message(self.sim.t_us * 1000, msg.ts1))

    def _ping(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``handle_message_ping``: a request (targets 0/0) goes back to its sender."""
        if msg.target_system == 0 and msg.target_component == 0:
            link.send(M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _mission_request_list(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        mission_type = getattr(msg, "mission_type", 0)
        link.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0, mission_type))
