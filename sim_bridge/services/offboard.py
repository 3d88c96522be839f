"""Offboard set-points: SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED, motor commands; lockstep release.

Only set-points addressed to us or broadcast are used; others are counted in
``setpoints_other_target`` and ignored (PX4 ``MavlinkReceiver``).

* SET_ATTITUDE_TARGET, as PX4 ``handle_message_set_attitude_target`` reads the
  type mask (``ATTITUDE_TARGET_TYPEMASK``): attitude unless ATTITUDE_IGNORE (then body
  rates unless roll or pitch rate is ignored), BODY_YAW_RATE_IGNORE ignores the yaw rate
  (with an attitude it is the yaw feed-forward), THROTTLE_IGNORE ignores thrust, bit 32
  (THRUST_BODY_SET) takes ``-thrust_body[2]`` from the MAVLink 2 extension (parsed from the
  raw payload: pymavlink's common.xml lacks it). Thrust is normalized [0, 1] along body -z.
  With thrust ignored we keep the last valid thrust (PX4 v1.14 sends 0).
* SET_POSITION_TARGET_LOCAL_NED: position / velocity / acceleration by the type mask
  (``POSITION_TARGET_TYPEMASK``: X/Y/Z, VX/VY/VZ, AX/AY/AZ ignore bits, YAW and YAW_RATE
  ignore; FORCE_SET is refused), frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and
  BODY_OFFSET_NED (offsets from the current position, body frames rotated by the current
  heading).
* SET_ACTUATOR_CONTROL_TARGET group 0 and HIL_ACTUATOR_CONTROLS: ``controls[0..n-1]``
  are rotor commands ``u`` in [0, 1] -- our documented extension (PX4 v1.14+ has no
  MAVLink path for motor commands; MAVSDK ``Offboard.set_actuator_control`` sends exactly
  this message).

Lockstep (:mod:`sim_bridge.lockstep`): a set-point stamped with the current tick time
(``time_usec`` for the motor messages, ``time_boot_ms`` for the others) releases the tick,
even when the vehicle rejects it (the last valid one keeps flying). ``SIM_LS_DELAY = N``
hands set-points to the vehicle N ticks after they arrived.

This is the vehicle's hot path in lockstep (one set-point per tick, decoded by
:mod:`geopid.mavlink.wire` in :mod:`sim_bridge.link`): the handlers read the message fields
directly and build the set-point once.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.link import Link
from sim_bridge.navigator import yaw_of
from sim_bridge.services.base import Service, handles
from sim_bridge.setpoints import AttitudeSetpoint, MotorSetpoint, PositionSetpoint, RateSetpoint, Setpoint

if TYPE_CHECKING:
    from sim_bridge.endpoint import Endpoint

M = mavlink2

# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK).
ATT_IGNORE_ROLL_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
ATT_IGNORE_PITCH_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
ATT_IGNORE_YAW_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
ATT_THRUST_BODY_SET = 32  # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET: not in pymavlink's common.xml
ATT_IGNORE_THRUST = M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATT_IGNORE_ATTITUDE = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
# SET_ATTITUDE_TARGET payload: 39 bytes, then the thrust_body[3] extension (3 floats).
_ATT_BASE_LEN = 39
# POSITION_TARGET_TYPEMASK bits.
POS_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE,
    M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
    M.POSITION_TARGET_TYPEMASK_Z_IGNORE,
)
VEL_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE,
    M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE,
)
ACC_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_AX_IGNORE,
    M.POSITION_TARGET_TYPEMASK_AY_IGNORE,
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE,
)
POS_FORCE_SET = M.POSITION_TARGET_TYPEMASK_FORCE_SET
POS_IGNORE_YAW = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
POS_IGNORE_YAW_RATE = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

_POS_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)


def _rz(yaw: float) -> np.ndarray:
    """Rotation (3, 3) by ``yaw`` (rad) about world down."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def thrust_body(msg: mavlink2.MAVLink_message) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET.thrust_body (MAVLink 2 extension, zero-padded as MAVLink 2 truncates)."""
    buf = bytes(msg.get_msgbuf())
    header = msg.get_header()
    payload = buf[10 : 10 + header.mlen] if buf[:1] == b"\xfd" else b""
    ext = (payload[_ATT_BASE_LEN : _ATT_BASE_LEN + 12] + b"\x00" * 12)[:12]
    x, y, z = struct.unpack("<fff", ext)
    return x, y, z


class OffboardService(Service):
    """The set-point messages and the SIM_LS_DELAY queue (module docstring)."""

    def __init__(self, ep: Endpoint) -> None:
        super().__init__(ep)
        self._last_thrust: float | None = None
        self._delayed: deque[tuple[int, Setpoint | str]] = deque()  # (lockstep tick due, set-point)

    def _offboard(self, sp: Setpoint | str, stamp_us: int | None, stamp_ms: int | None) -> None:
        """Hand a set-point (or the reason it is unusable) to the vehicle, then let the
        lockstep decide whether to step: a stamped set-point releases its tick even when
        the vehicle rejects it (the last valid one keeps flying)."""
        ep = self.ep
        ep.counters.setpoints += 1
        ls = ep.lockstep
        delay = int(ep.sim.params["SIM_LS_DELAY"]) if ls is not None else 0
        if delay > 0:
            assert ls is not None
            self._delayed.append((ls.ticks + delay, sp))
        else:
            self.release_delayed(everything=True)  # SIM_LS_DELAY just set to 0: keep the order
            self._apply_setpoint(sp)
        if ls is not None and ep.on_tick is not None:
            if ls.on_setpoint(stamp_us, stamp_ms, ep.wall()):
                ep.on_tick()

    def _apply_setpoint(self, sp: Setpoint | str) -> None:
        sim = self.ep.sim
        if isinstance(sp, str):
            sim.vehicle.reject_setpoint(sim.t, sp)
        else:
            sim.vehicle.offboard_setpoint(sim.t, sp)

    def release_delayed(self, everything: bool = False) -> None:
        """Lockstep with ``SIM_LS_DELAY = N``: hand the vehicle the set-points that arrived N ticks
        ago (the server calls this before it steps a tick), or all that wait (``everything``)."""
        q = self._delayed
        if not q:
            return
        ls = self.ep.lockstep
        ticks = ls.ticks if ls is not None else 0
        while q and (everything or q[0][0] <= ticks):
            self._apply_setpoint(q.popleft()[1])

    @handles(M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET)
    def set_attitude_target(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        if not self.ep.for_us(msg.target_system, msg.target_component):
            self.ep.counters.setpoints_other_target += 1
            return
        mask = int(msg.type_mask)
        attitude = not (mask & ATT_IGNORE_ATTITUDE)
        rates = not (mask & ATT_IGNORE_ROLL_RATE) and not (mask & ATT_IGNORE_PITCH_RATE)
        if mask & ATT_THRUST_BODY_SET:
            thrust = -thrust_body(msg)[2]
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
            self.ep.counters.setpoints_unsupported += 1
            self._offboard("attitude setpoint: type_mask ignores attitude and rates", None, int(msg.time_boot_ms))
            return
        if math.isfinite(thrust) and 0.0 <= thrust <= 1.0:
            self._last_thrust = thrust
        self._offboard(sp, None, int(msg.time_boot_ms))

    @handles(M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)
    def set_position_target_local_ned(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        ep = self.ep
        if not ep.for_us(msg.target_system, msg.target_component):
            ep.counters.setpoints_other_target += 1
            return
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        nan = math.nan
        if frame not in _POS_FRAMES or mask & POS_FORCE_SET:
            ep.counters.setpoints_unsupported += 1
            why = f"frame {frame} not supported" if frame not in _POS_FRAMES else "force setpoints not supported"
            self._offboard(f"position setpoint: {why}", None, int(msg.time_boot_ms))
            return
        pos = np.array([nan if mask & b else v for b, v in zip(POS_IGNORE, (msg.x, msg.y, msg.z))], dtype=float)
        vel = np.array([nan if mask & b else v for b, v in zip(VEL_IGNORE, (msg.vx, msg.vy, msg.vz))], dtype=float)
        acc = np.array([nan if mask & b else v for b, v in zip(ACC_IGNORE, (msg.afx, msg.afy, msg.afz))], dtype=float)
        state = ep.sim.state
        if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            rz = _rz(yaw_of(state))
            pos, vel, acc = (np.where(np.isfinite(a), rz @ np.nan_to_num(a), nan) for a in (pos, vel, acc))
        if frame != M.MAV_FRAME_LOCAL_NED:
            pos = pos + state.position
        yaw = nan if mask & POS_IGNORE_YAW else float(msg.yaw)
        yaw_rate = nan if mask & POS_IGNORE_YAW_RATE else float(msg.yaw_rate)
        sp = PositionSetpoint(position=pos, velocity=vel, acceleration=acc, yaw=yaw, yaw_rate=yaw_rate)
        self._offboard(sp, None, int(msg.time_boot_ms))

    @handles(M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET)
    def set_actuator_control_target(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        ep = self.ep
        if not ep.for_us(msg.target_system, msg.target_component):
            ep.counters.setpoints_other_target += 1
            return
        if msg.group_mlx != 0:
            ep.counters.setpoints_unsupported += 1
            return
        n = ep.sim.airframe.n_rotors
        self._offboard(MotorSetpoint(np.array(msg.controls[:n], dtype=float)), int(msg.time_usec), None)

    @handles(M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS)
    def hil_actuator_controls(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        n = self.ep.sim.airframe.n_rotors
        self._offboard(MotorSetpoint(np.array(msg.controls[:n], dtype=float)), int(msg.time_usec), None)
