"""Vehicle logic: arming, modes, offboard rules, failsafe, land detection (PX4 commander, simplified).

Pure logic on simulated time ``t`` (s) and the plant state; no MAVLink, no
sockets, no wall clock. The endpoint turns messages into the calls below and
puts :class:`Notice` objects on the wire as STATUSTEXT.

PX4 behaviours copied, with their source:

* Arming (``Commander::handle_command`` ``VEHICLE_CMD_COMPONENT_ARM_DISARM``):
  ``param2 == 21196`` forces; a refused transition answers
  ``TEMPORARILY_REJECTED``; disarming in the air without force is refused
  ("Disarming denied! Not landed", ``Commander::disarm``). Our preflight checks
  (PX4 runs its health-and-arming checks; these are the ones that apply to a
  simulated vehicle): the state is valid (finite, the simulation has not
  failed), the tilt is at most ``SIM_ARM_TILT`` degrees, and in Offboard a
  set-point stream exists (PX4's mode requirement ``offboard_control_signal_lost``).
  Forcing skips the tilt and mode checks, never the state check.
* Mode switch (``VEHICLE_CMD_DO_SET_MODE``): refused with ``TEMPORARILY_REJECTED``
  when the mode cannot run. Offboard needs the set-point stream; the manual modes
  need RC, which a simulated vehicle does not have; Mission, Return, Follow Me
  and Precision Land are not implemented here.
* Offboard stream (``HealthAndArmingChecks/checks/offboardCheck.cpp``): PX4 calls
  the signal present while the last set-point is younger than ``COM_OF_LOSS_T``.
  PX4's documentation asks for a stream above 2 Hz before the switch; we require
  both: *entering* Offboard (and arming in it) needs a valid set-point younger
  than ``min(0.5 s, COM_OF_LOSS_T)``; *staying* needs one younger than
  ``COM_OF_LOSS_T``. Rejected set-points do not count (a rejected stream is a lost
  stream).
* Offboard loss failsafe (PX4 failsafe framework, ``COM_OBL_RC_ACT`` and
  ``COM_FAIL_ACT_T``): switch to Hold at once, then after ``COM_FAIL_ACT_T`` take
  the action. Without RC the RC modes (0 Position, 1 Altitude, 2 Manual) are not
  available and, like Return (3, not implemented), fall back to Land; 4 is Land;
  5 is Hold (stay). Any accepted mode change ends the failsafe.
* Auto disarm (``Commander`` ``_auto_disarm_landed``): landed for
  ``COM_DISARM_LAND`` seconds after a flight, or for ``COM_DISARM_PRFLT`` seconds
  after arming without taking off; negative values turn either off.
* Takeoff (``VEHICLE_CMD_NAV_TAKEOFF``) and Land (``VEHICLE_CMD_NAV_LAND``) are mode
  switches to ``AUTO_TAKEOFF`` / ``AUTO_LAND``; a finished takeoff continues in Hold
  (PX4 navigator switches to Loiter).

Land detector (ours, in the spirit of PX4 ``MulticopterLandDetector``): the vehicle
is *on ground* when it is within 5 cm of the ground plane ``z = 0`` and its
vertical speed is below 0.3 m/s; it *lands* after being on ground for 0.3 s
(at once while disarmed), stays landed while on ground, and is *in the air*
as soon as it is not on ground.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim_bridge.modes import LandedState, Mode, Result, Severity
from sim_bridge.navigator import Navigator
from sim_bridge.notices import NoticeLimiter
from sim_bridge.params import ParamTable
from sim_bridge.plant.state import VehicleState
from sim_bridge.setpoints import Idle, Setpoint, validate

# PX4 VEHICLE_CMD_COMPONENT_ARM_DISARM param2 magic for "force".
FORCE_MAGIC = 21196
# The "above 2 Hz" rule of PX4's offboard documentation: largest set-point age (s)
# for entering Offboard.
OFFBOARD_ENTRY_MAX_AGE = 0.5
# Land detector (see module docstring).
GROUND_HEIGHT = 0.05  # m above z = 0
GROUND_VZ = 0.3  # m/s
LANDED_TIME = 0.3  # s
# Rejected set-points: at most one STATUSTEXT per this much simulated time (s).
REJECT_NOTICE_PERIOD = 1.0

_NO_RC_MODES = (Mode.MANUAL, Mode.STABILIZED, Mode.ACRO)
_UNSUPPORTED_MODES = (Mode.MISSION, Mode.RTL, Mode.FOLLOW, Mode.PRECLAND)
_HOLD_LIKE = (Mode.HOLD, Mode.POSCTL, Mode.ALTCTL)


@dataclass(frozen=True)
class Notice:
    """A message for the operator (STATUSTEXT).

    Attributes:
        severity: MAVLink severity.
        text: the message.
        limited: an answer to a command (why it was refused, or what an accepted one
            does), which a client can repeat at will: the endpoint rate-limits these
            (:class:`~sim_bridge.notices.NoticeLimiter`, docs/reliability.md S3).
    """

    severity: Severity
    text: str
    limited: bool = False


@dataclass
class Counters:
    """Counts of what the vehicle accepted and refused."""

    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    commands_rejected: int = 0


def tilt_deg(state: VehicleState) -> float:
    """Angle (deg) between body z and world z, in [0, 180].

    The tilt is the angle of the smallest rotation taking world z onto body z
    (``R e3``), so heading does not count: not ``geopid.so3.angle(R)``, which is the
    whole rotation's angle and would call a level vehicle facing east "tilted 90 deg".
    Written in the same atan2 form as :func:`geopid.so3.angle` (``atan2(|sin|, cos)``:
    accurate near 0 and 180 deg, where acos of ``R[2, 2]`` loses digits).
    """
    r = state.R
    return math.degrees(math.atan2(math.hypot(float(r[0, 2]), float(r[1, 2])), float(r[2, 2])))


class Vehicle:
    """Commander state machine of one vehicle.

    Args:
        params: the parameter table (read on every use, so sets take effect at once).
        n_rotors: rotor count (to validate motor set-points).
        initial_mode: mode at start (PX4 SITL without RC comes up in Hold here).
    """

    def __init__(self, params: ParamTable, n_rotors: int, initial_mode: Mode = Mode.HOLD) -> None:
        self._p = params
        self._n = int(n_rotors)
        self.navigator = Navigator(params)
        self.counters = Counters()
        self._armed = False
        self._mode = initial_mode
        self._notices: list[Notice] = []
        self._offboard_sp: Setpoint | None = None
        self._sp_time: float | None = None  # sim time of the last valid offboard set-point
        self._reject_notices = NoticeLimiter(REJECT_NOTICE_PERIOD)
        self._on_ground_since: float | None = 0.0
        self._landed = True
        self._in_air = False
        self._taken_off = False
        self._armed_at = 0.0
        self._landed_since: float | None = 0.0
        self._failsafe = False
        self._failsafe_action_at = math.inf
        self._state_valid = True
        self._invalid_reason = ""
        self._mode_changes = 0
        #: called ``(armed, why)`` on every arming and disarming (the flight log follows it);
        #: ``why`` is the reason of the STATUSTEXT ("external command", "landing", ...).
        self.on_arming: Callable[[bool, str], None] | None = None

    # -- queries ---------------------------------------------------------------------------

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def failsafe(self) -> bool:
        """True while an offboard-loss failsafe is active."""
        return self._failsafe

    @property
    def landed(self) -> bool:
        return self._landed

    @property
    def state_valid(self) -> bool:
        return self._state_valid

    @property
    def mode_changes(self) -> int:
        """Number of mode changes so far (lets the server notice one)."""
        return self._mode_changes

    def landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE.landed_state."""
        if self._landed:
            return LandedState.ON_GROUND
        if self._mode is Mode.TAKEOFF:
            return LandedState.TAKEOFF
        if self._mode is Mode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def offboard_setpoint_age(self, t: float) -> float:
        """Age (s) of the last valid offboard set-point; inf if none."""
        return math.inf if self._sp_time is None else t - self._sp_time

    def offboard_stream_ok(self, t: float) -> bool:
        """A stream good enough to enter Offboard (module docstring)."""
        limit = min(OFFBOARD_ENTRY_MAX_AGE, float(self._p["COM_OF_LOSS_T"]))
        return self.offboard_setpoint_age(t) <= limit

    def can_arm(self, state: VehicleState) -> bool:
        """Would a plain (not forced) arm pass the preflight checks now (SYS_STATUS prearm bit)."""
        return self._preflight_failure(0.0, state, check_mode=False) is None

    def drain_notices(self) -> list[Notice]:
        """Messages produced since the last call, oldest first."""
        out, self._notices = self._notices, []
        return out

    def _notice(self, severity: Severity, text: str) -> None:
        self._notices.append(Notice(severity, text))

    def _refuse(self, severity: Severity, text: str) -> None:
        """A refused command: count it and say why (a rate-limited notice)."""
        self.counters.commands_rejected += 1
        self._notices.append(Notice(severity, text, limited=True))

    def notify(self, severity: Severity, text: str) -> None:
        """Queue a message for the operator (STATUSTEXT) from outside the commander logic."""
        self._notice(severity, text)

    # -- commands --------------------------------------------------------------------------

    def _preflight_failure(self, t: float, state: VehicleState, check_mode: bool = True) -> str | None:
        if not self._state_valid:
            return f"invalid vehicle state ({self._invalid_reason})"
        limit = float(self._p["SIM_ARM_TILT"])
        tilt = tilt_deg(state)
        if tilt > limit:
            return f"vehicle not level ({tilt:.0f} deg > {limit:.0f} deg)"
        if check_mode:
            if self._mode is Mode.OFFBOARD and not self.offboard_stream_ok(t):
                return "no offboard setpoint stream"
            if self._mode in _NO_RC_MODES:
                return f"{self._mode.label} mode needs manual control input"
        return None

    def request_arm(self, t: float, state: VehicleState, force: bool = False) -> Result:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM param1 = 1)."""
        if self._armed:
            return Result.ACCEPTED
        if not self._state_valid:
            self._refuse(Severity.CRITICAL, f"Arming denied: invalid vehicle state ({self._invalid_reason})")
            return Result.TEMPORARILY_REJECTED
        if not force:
            reason = self._preflight_failure(t, state)
            if reason is not None:
                self._refuse(Severity.CRITICAL, f"Arming denied: {reason}")
                return Result.TEMPORARILY_REJECTED
        self._armed = True
        self._armed_at = t
        self._taken_off = not self._landed
        self._landed_since = t if self._landed else None
        self._notice(Severity.INFO, "Armed by external command")
        if self.on_arming is not None:
            self.on_arming(True, "external command")
        if self._mode in _HOLD_LIKE + (Mode.TAKEOFF, Mode.LAND):
            self.navigator.enter(self._mode, state)
        return Result.ACCEPTED

    def request_disarm(self, t: float, state: VehicleState, force: bool = False) -> Result:
        """Disarm (param1 = 0); ``force`` (param2 = 21196) also in the air (kill)."""
        if not self._armed:
            return Result.ACCEPTED
        if not force and not self._landed:
            self._refuse(Severity.CRITICAL, "Disarming denied! Not landed")
            return Result.TEMPORARILY_REJECTED
        self._disarm("external command" if not force else "forced external command")
        return Result.ACCEPTED

    def _disarm(self, why: str) -> None:
        self._armed = False
        self._notice(Severity.INFO, f"Disarmed by {why}")
        self._failsafe = False
        self._failsafe_action_at = math.inf
        if self.on_arming is not None:
            self.on_arming(False, why)

    def request_mode(self, t: float, state: VehicleState, mode: Mode | None, what: str = "") -> Result:
        """Switch to ``mode`` (None: a PX4 mode number we do not know; ``what`` names it)."""
        if mode is None:
            self._refuse(Severity.CRITICAL, f"Unsupported mode {what}".strip())
            return Result.TEMPORARILY_REJECTED
        reason = None
        if mode in _NO_RC_MODES:
            reason = "no manual control input"
        elif mode in _UNSUPPORTED_MODES:
            reason = "not supported by sim-bridge"
        elif mode is Mode.OFFBOARD and not self.offboard_stream_ok(t):
            reason = "no offboard setpoints"
        if reason is not None:
            self._refuse(Severity.CRITICAL, f"Switching to {mode.label} is currently not possible: {reason}")
            return Result.TEMPORARILY_REJECTED
        self._set_mode(mode, state)
        self._failsafe = False
        self._failsafe_action_at = math.inf
        return Result.ACCEPTED

    def _set_mode(self, mode: Mode, state: VehicleState, takeoff_target_z: float = math.nan) -> None:
        note = self.navigator.enter(mode, state, takeoff_target_z)
        if note:
            self._notices.append(Notice(Severity.WARNING, note, limited=True))  # e.g. a takeoff altitude raised
        if mode is not self._mode:
            self._mode = mode
            self._mode_changes += 1

    def request_takeoff(self, t: float, state: VehicleState, target_z: float = math.nan) -> Result:
        """MAV_CMD_NAV_TAKEOFF: Takeoff mode (``target_z`` NED m, NaN for ``MIS_TAKEOFF_ALT``)."""
        self._set_mode(Mode.TAKEOFF, state, target_z)
        self._failsafe = False
        self._failsafe_action_at = math.inf
        return Result.ACCEPTED

    def request_land(self, t: float, state: VehicleState) -> Result:
        """MAV_CMD_NAV_LAND: Land mode at the current position."""
        self._set_mode(Mode.LAND, state)
        self._notices.append(Notice(Severity.INFO, "Landing at current position", limited=True))
        self._failsafe = False
        self._failsafe_action_at = math.inf
        return Result.ACCEPTED

    def request_reposition(
        self, t: float, state: VehicleState, position: np.ndarray, yaw: float, change_mode: bool
    ) -> Result:
        """MAV_CMD_DO_REPOSITION: move the Hold target (NED m; NaN entries keep the current)."""
        if change_mode and self._mode is not Mode.HOLD:
            self._set_mode(Mode.HOLD, state)
            self._failsafe = False
        if self._mode is not Mode.HOLD:
            self._refuse(Severity.CRITICAL, "Reposition command rejected")
            return Result.TEMPORARILY_REJECTED
        self.navigator.set_hold(position, yaw)
        return Result.ACCEPTED

    def terminate(self, t: float) -> Result:
        """MAV_CMD_DO_FLIGHTTERMINATION: motors off now."""
        if self._armed:
            self._disarm("flight termination")
        return Result.ACCEPTED

    def controller_failed(self, t: float, state: VehicleState, reason: str) -> None:
        """The onboard controller could not fly the current set-point: Hold (or motors off on the ground)."""
        self._notice(Severity.CRITICAL, f"Controller error, holding: {reason}")
        self.counters.setpoints_rejected += 1
        self._offboard_sp = None
        self._set_mode(Mode.HOLD, state)
        self._failsafe = self._armed

    def state_failed(self, reason: str) -> None:
        """The simulation can no longer produce a valid state: disarm and refuse to arm."""
        if self._state_valid:
            self._notice(Severity.EMERGENCY, f"Simulation failed: {reason}")
        self._state_valid = False
        self._invalid_reason = reason
        if self._armed:
            self._disarm("simulation failure")

    # -- set-points ------------------------------------------------------------------------

    def offboard_setpoint(self, t: float, sp: Setpoint) -> bool:
        """Take a set-point from the offboard link; False (counted, noticed) when invalid.

        A rejected set-point leaves the last valid one in force and does not
        refresh the stream (so a stream of bad set-points trips the failsafe).
        """
        reason = validate(sp, self._n)
        if reason is not None:
            self.reject_setpoint(t, reason)
            return False
        self.counters.setpoints_accepted += 1
        self._offboard_sp = sp
        self._sp_time = t
        return True

    def reject_setpoint(self, t: float, reason: str) -> None:
        """Count an unusable set-point; STATUSTEXT at most once per ``REJECT_NOTICE_PERIOD`` of
        simulated time (the text carries the running count)."""
        self.counters.setpoints_rejected += 1
        if self._reject_notices.admit(t) is not None:
            self._notice(Severity.WARNING, f"Rejected {reason} ({self.counters.setpoints_rejected} so far)")

    # -- the periodic update -----------------------------------------------------------------

    def update(self, t: float, state: VehicleState) -> None:
        """Advance land detection, auto disarm, takeoff hand-over and the failsafe to time ``t``."""
        self._update_land_detector(t, state)
        if not self._armed:
            return
        if self._mode is Mode.TAKEOFF and self.navigator.takeoff_done(state):
            self._notice(Severity.INFO, "Takeoff complete")
            self._set_mode(Mode.HOLD, state)
            self.navigator.hold_takeoff_target()
        self._update_failsafe(t, state)
        self._update_auto_disarm(t)

    def _update_land_detector(self, t: float, state: VehicleState) -> None:
        on_ground = float(state.position[2]) >= -GROUND_HEIGHT and abs(float(state.velocity[2])) < GROUND_VZ
        if on_ground:
            if self._on_ground_since is None:
                self._on_ground_since = t
            landed = self._landed or not self._armed or t - self._on_ground_since >= LANDED_TIME
        else:
            self._on_ground_since = None
            landed = False
        if landed and not self._landed:
            self._landed_since = t
        elif not landed and self._landed and self._armed:
            self._taken_off = True
        self._landed = landed
        if not landed:
            self._landed_since = None

    def _update_auto_disarm(self, t: float) -> None:
        if not self._landed or self._landed_since is None:
            return
        if self._taken_off:
            limit, why = float(self._p["COM_DISARM_LAND"]), "landing"
            since = self._landed_since
        else:
            limit, why = float(self._p["COM_DISARM_PRFLT"]), "auto preflight disarming"
            since = max(self._landed_since, self._armed_at)
        if limit >= 0.0 and t - since >= limit:
            self._disarm(why)

    def _update_failsafe(self, t: float, state: VehicleState) -> None:
        loss_t = float(self._p["COM_OF_LOSS_T"])
        if self._mode is Mode.OFFBOARD and self.offboard_setpoint_age(t) > loss_t:
            action = int(self._p["COM_OBL_RC_ACT"])
            self._set_mode(Mode.HOLD, state)
            self._failsafe = True
            if action == 5:
                self._failsafe_action_at = math.inf
                self._notice(Severity.CRITICAL, "Failsafe: offboard signal lost, holding")
            else:
                delay = float(self._p["COM_FAIL_ACT_T"])
                self._failsafe_action_at = t + delay
                self._notice(Severity.CRITICAL, f"Failsafe: offboard signal lost, holding, landing in {delay:g} s")
        if self._failsafe and t >= self._failsafe_action_at:
            self._failsafe_action_at = math.inf
            self._set_mode(Mode.LAND, state)
            self._notice(Severity.CRITICAL, "Failsafe activated: landing")

    # -- what to fly -----------------------------------------------------------------------------

    def control_setpoint(self) -> Setpoint | None:
        """What the onboard controllers should fly now; None for motors off (disarmed)."""
        if not self._armed:
            return None
        mode = self._mode
        if mode is Mode.OFFBOARD:
            return Idle() if self._offboard_sp is None else self._offboard_sp
        if mode is Mode.TAKEOFF:
            return self.navigator.setpoint(mode)
        if self._landed:
            return Idle()
        return self.navigator.setpoint(mode)
