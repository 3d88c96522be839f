"""Stream offboard attitude set-points to a PX4 vehicle from your own code.

:class:`OffboardAttitudeStream` keeps a ``SET_ATTITUDE_TARGET`` stream alive at a
fixed rate in its own thread, does PX4's offboard handshake in PX4's order
(stream first, then the switch to OFFBOARD, then arming: Commander refuses
OFFBOARD without a recent set-point, ``offboardCheck.cpp``; MAVSDK's
``offboard_impl.cpp`` also needs a set-point before ``start()``), watches the
vehicle's HEARTBEAT for the mode, and stops streaming when it loses the vehicle
or the vehicle leaves OFFBOARD (a pilot or a failsafe took over: never fight it).

Example (real time; the vehicle is PX4 SITL instance 0 or ``sim-bridge``)::

    from companion.offboard import OffboardAttitudeStream

    with OffboardAttitudeStream("udpin://0.0.0.0:14540", rate_hz=50) as ob:
        ob.set_attitude_euler(0.0, 0.0, 0.0, thrust=0.0)   # the first set-point
        ob.start()                                        # stream -> OFFBOARD -> arm
        t0 = time.monotonic()
        while time.monotonic() - t0 < 5.0:
            s = ob.state                                  # freshest StateEstimate (NED, SI)
            thrust = ob.hover_thrust + 0.1 * (s.position[2] + 2.0) + 0.05 * s.velocity[2]
            ob.set_attitude_euler(0.0, 0.0, 0.0, thrust=thrust)
            time.sleep(0.02)
        ob.land()                                         # AUTO.LAND; the stream stops

Frames and units: quaternions ``(w, x, y, z)`` body FRD to NED, angles in rad,
rates in rad/s body FRD, thrust normalized 0..1 along body -z (see
:class:`companion.outputs.ThrustMapping` for how to get it from Newtons).
Errors (refusals, timeouts, loss) raise :class:`OffboardError` with the vehicle's
answer in the message; STATUSTEXT warnings go to ``on_message``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as M

from companion import console
from companion.link import (
    ARM_DISARM_FORCE,
    TYPEMASK_ATTITUDE_IGNORE,
    TYPEMASK_PITCH_RATE_IGNORE,
    TYPEMASK_ROLL_RATE_IGNORE,
    TYPEMASK_YAW_RATE_IGNORE,
    LinkError,
    LinkEvent,
    MavLink,
    VehicleStatus,
    command_name,
    result_name,
)
from companion.state_estimate import StateEstimate
from geopid.mavlink import px4_modes

_IGNORE_RATES = TYPEMASK_ROLL_RATE_IGNORE | TYPEMASK_PITCH_RATE_IGNORE | TYPEMASK_YAW_RATE_IGNORE


class OffboardError(RuntimeError):
    """The vehicle refused, did not answer, or was lost; the message says which."""


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) to a quaternion ``(w, x, y, z)``, body FRD to NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


class OffboardAttitudeStream:
    """A fixed-rate SET_ATTITUDE_TARGET stream with PX4's offboard handshake (module docstring).

    Args:
        url: connection URL (``udpin://0.0.0.0:14540``, ``udpout://...``, ``serial://...``).
        rate_hz: stream rate (Hz); PX4 needs > 2 Hz, 50 Hz or more is usual.
        connect_timeout: seconds to wait for the vehicle in :meth:`connect`.
        heartbeat_timeout: no HEARTBEAT for this long = vehicle lost (s).
        state_rate_hz: ODOMETRY rate to ask for (Hz).
        hover_thrust: the vehicle's normalized hover thrust (a hint for your controller).
        on_message: called with ``(text, is_warning)`` for every vehicle STATUSTEXT,
            refusal and loss (default: stderr).
    """

    def __init__(
        self,
        url: str,
        rate_hz: float = 50.0,
        connect_timeout: float = 10.0,
        heartbeat_timeout: float = 3.0,
        state_rate_hz: float = 50.0,
        hover_thrust: float = 0.5,
        on_message: Callable[[str, bool], None] | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and 2.0 < rate_hz <= 1000.0):
            raise ValueError(f"rate_hz: PX4 needs a stream above 2 Hz (and we stop at 1000), got {rate_hz!r}")
        self.url = url
        self.rate_hz = float(rate_hz)
        self.connect_timeout = float(connect_timeout)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.state_rate_hz = float(state_rate_hz)
        self.hover_thrust = float(hover_thrust)
        self.on_message = on_message or (lambda text, warning: (console.warn if warning else console.info)(text))
        self.link: MavLink | None = None
        self._lock = threading.Lock()
        self._setpoint: tuple[tuple[float, ...], tuple[float, ...], float, int] | None = None
        self._streaming = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._acks: dict[int, int] = {}
        self._ack_cond = threading.Condition()
        self._offboard_confirmed_at: float | None = None
        self.lost_reason: str = ""
        self.sent = 0

    # -- connection --------------------------------------------------------------------------

    def connect(self) -> VehicleStatus:
        """Open the link, wait for the vehicle, ask for ODOMETRY, start the stream thread (idle)."""
        if self.link is not None:
            assert self.link.vehicle is not None
            return self.link.vehicle
        try:
            link = MavLink(self.url).open()
            link.start_heartbeat()
            v = link.wait_vehicle(self.connect_timeout)
        except LinkError as exc:
            if "link" in locals():
                link.close()
            raise OffboardError(str(exc)) from None
        self.link = link
        link.start_reader()
        link.request_message_interval(M.MAVLINK_MSG_ID_ODOMETRY, 1e6 / self.state_rate_hz)
        self._thread = threading.Thread(target=self._run, name="offboard-stream", daemon=True)
        self._thread.start()
        return v

    def close(self) -> None:
        """Stop streaming and close the link (does not disarm)."""
        self._streaming.clear()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.link is not None:
            self.link.close()
            self.link = None

    def __enter__(self) -> OffboardAttitudeStream:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- what we know --------------------------------------------------------------------------

    @property
    def state(self) -> StateEstimate | None:
        """The freshest vehicle state (world NED, body FRD, SI), or None."""
        return None if self.link is None else self.link.latest_state

    @property
    def vehicle(self) -> VehicleStatus | None:
        return None if self.link is None else self.link.vehicle

    @property
    def active(self) -> bool:
        """True while we stream set-points."""
        return self._streaming.is_set()

    @property
    def in_offboard(self) -> bool:
        v = self.vehicle
        return bool(v is not None and v.is_offboard)

    # -- set-points ------------------------------------------------------------------------------

    def set_attitude(self, q: Sequence[float], thrust: float, body_rates: Sequence[float] | None = None) -> None:
        """Attitude ``q`` (w, x, y, z) and thrust 0..1; ``body_rates`` (rad/s) as feed-forward, or None."""
        qn = np.asarray(q, dtype=float)
        if qn.shape != (4,) or not np.all(np.isfinite(qn)) or np.linalg.norm(qn) < 1e-6:
            raise ValueError(f"q: expected 4 finite numbers (w, x, y, z), got {q!r}")
        qn = qn / np.linalg.norm(qn)
        rates = (0.0, 0.0, 0.0) if body_rates is None else tuple(float(x) for x in body_rates)
        mask = 0 if body_rates is not None else _IGNORE_RATES  # ignore the rates when none are given
        self._set(tuple(float(x) for x in qn), rates, thrust, mask)

    def set_attitude_euler(self, roll: float, pitch: float, yaw: float, thrust: float) -> None:
        """Attitude as ZYX Euler angles (rad) and thrust 0..1."""
        self.set_attitude(quat_from_euler(roll, pitch, yaw), thrust)

    def set_rates(self, body_rates: Sequence[float], thrust: float) -> None:
        """Body rates (rad/s, FRD) and thrust 0..1 for PX4's rate controller."""
        rates = tuple(float(x) for x in body_rates)
        self._set((1.0, 0.0, 0.0, 0.0), rates, thrust, TYPEMASK_ATTITUDE_IGNORE)

    def _set(self, q: tuple[float, ...], rates: tuple[float, ...], thrust: float, mask: int) -> None:
        t = float(thrust)
        if not (len(rates) == 3 and all(math.isfinite(x) for x in rates) and math.isfinite(t)):
            raise ValueError(f"set-point not finite: rates {rates!r}, thrust {thrust!r}")
        with self._lock:
            self._setpoint = (q, rates, min(max(t, 0.0), 1.0), mask)

    # -- the handshake ----------------------------------------------------------------------------

    def start(self, timeout: float = 5.0, arm: bool = True, prestream_s: float = 0.5) -> None:
        """Stream, then OFFBOARD, then arm (PX4's order). Raises :class:`OffboardError`."""
        if self.link is None:
            self.connect()
        if self._setpoint is None:
            raise OffboardError("set a first set-point (set_attitude / set_rates) before start(), as PX4 needs one")
        self.lost_reason = ""
        self._streaming.set()
        time.sleep(prestream_s)
        self._check_alive()
        self._command(
            M.MAV_CMD_DO_SET_MODE,
            (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_modes.MAIN_OFFBOARD),
            "switch to OFFBOARD",
            timeout,
        )
        self._await_heartbeat(lambda v: v.is_offboard, "OFFBOARD")
        self._offboard_confirmed_at = time.monotonic()
        if arm:
            self.arm(timeout)

    def arm(self, timeout: float = 5.0) -> None:
        """Arm, and wait until the HEARTBEAT says so (PX4 sends it at 1 Hz)."""
        self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arm", timeout)
        self._await_heartbeat(lambda v: v.armed, "armed")

    def _await_heartbeat(self, ok: Callable[[VehicleStatus], bool], what: str, timeout: float = 3.0) -> None:
        """After an accepted command: a heartbeat must show it within ``timeout`` s (MAVSDK waits 3 s too)."""
        deadline = time.monotonic() + timeout
        while True:
            self._check_alive()
            v = self.vehicle
            if v is not None and ok(v):
                return
            if time.monotonic() > deadline:
                now = v.mode_name + (", armed" if v.armed else ", disarmed") if v is not None else "nothing"
                raise OffboardError(
                    f"the vehicle accepted the command but its heartbeat does not show {what} "
                    f"after {timeout:g} s (it shows {now})"
                )
            time.sleep(0.02)

    def disarm(self, timeout: float = 5.0, force: bool = False) -> None:
        """Disarm (PX4 refuses in the air unless ``force``: that kills the motors)."""
        self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, ARM_DISARM_FORCE if force else 0.0), "disarm", timeout)

    def land(self, timeout: float = 5.0) -> None:
        """Switch to AUTO.LAND (PX4 lands and disarms) and stop streaming."""
        self._offboard_confirmed_at = None  # leaving OFFBOARD is what we ask for now
        land = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LAND)
        self._command(M.MAV_CMD_DO_SET_MODE, land, "switch to AUTO.LAND", timeout)
        self._streaming.clear()

    def stop(self) -> None:
        """Stop streaming now (PX4 leaves OFFBOARD after COM_OF_LOSS_T and runs its failsafe)."""
        self._streaming.clear()

    def _check_alive(self) -> None:
        if self.lost_reason:
            raise OffboardError(self.lost_reason)

    def _command(self, command: int, params: Sequence[float], what: str, timeout: float) -> None:
        assert self.link is not None
        deadline = time.monotonic() + timeout
        tries = 0
        last = None
        while time.monotonic() < deadline:
            self._check_alive()
            with self._ack_cond:
                self._acks.pop(command, None)
            self.link.command_long(command, params)
            tries += 1
            with self._ack_cond:
                self._ack_cond.wait_for(
                    lambda: command in self._acks, timeout=min(1.0, max(0.0, deadline - time.monotonic()))
                )
                result = self._acks.pop(command, None)
            if result == M.MAV_RESULT_ACCEPTED:
                return
            if result is not None and result != M.MAV_RESULT_IN_PROGRESS:
                last = result
                time.sleep(0.2)
        why = f"refused: {result_name(last)}" if last is not None else "no answer"
        raise OffboardError(f"{what} ({command_name(command)}) failed after {tries} tries: {why}")

    # -- the stream thread --------------------------------------------------------------------------

    def _on_event(self, ev: LinkEvent) -> None:
        if ev.kind == "ack":
            if not ev.accepted and ev.result != M.MAV_RESULT_IN_PROGRESS:
                self.on_message(f"vehicle refused {command_name(ev.command)}: {result_name(ev.result)}", True)
            with self._ack_cond:
                self._acks[ev.command] = ev.result
                self._ack_cond.notify_all()
        elif ev.kind == "text":
            self.on_message(f"vehicle says {ev.describe()}", ev.severity <= 4)

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            link = self.link
            if link is None:
                return
            for ev in link.drain_events():
                self._on_event(ev)
            now = time.monotonic()
            if self._streaming.is_set():
                self._watch(link, now)
            if self._streaming.is_set():
                with self._lock:
                    sp = self._setpoint
                if sp is not None:
                    q, rates, thrust, mask = sp
                    link.send_attitude_target(link.time_boot_ms(), q, rates, thrust, mask)
                    self.sent += 1
            nxt += period
            delay = nxt - time.monotonic()
            if delay < -period:  # fell behind (a stall): do not burst
                nxt = time.monotonic()
                delay = 0.0
            self._stop.wait(max(0.0, delay))

    def _watch(self, link: MavLink, now: float) -> None:
        """Stop streaming on a lost vehicle, or when it left OFFBOARD after we entered it."""
        if link.heartbeat_age(now) > self.heartbeat_timeout:
            self.lost_reason = f"vehicle lost: no heartbeat for {self.heartbeat_timeout:g} s; stream stopped"
        else:
            v = link.vehicle
            since = self._offboard_confirmed_at
            # A heartbeat sent after the switch (plus 1.5 s of slack) that does not say OFFBOARD:
            if v is not None and since is not None and v.received > since + 1.5 and not v.is_offboard:
                self.lost_reason = f"the vehicle left OFFBOARD (now {v.mode_name}); stream stopped"
        if self.lost_reason:
            self._streaming.clear()
            self._offboard_confirmed_at = None
            self.on_message(self.lost_reason, True)
