"""The companion's MAVLink 2 link to the autopilot (pymavlink), and nothing else.

Jobs (docs/CONTRACTS.md "The wire"):

* open a connection by URL (:mod:`companion.urls`: MAVSDK spellings translated
  to pymavlink's), check that a listening port is free first (pymavlink binds
  UDP with ``SO_REUSEADDR``, so a second listener on the same port would
  otherwise bind silently and steal half the packets);
* find the autopilot by its HEARTBEAT (``autopilot != MAV_AUTOPILOT_INVALID``),
  then speak as its onboard computer: our sysid = the vehicle's (PX4
  convention), compid 191 (``MAV_COMP_ID_ONBOARD_COMPUTER``), our HEARTBEAT
  ``MAV_TYPE_ONBOARD_CONTROLLER`` / ``MAV_AUTOPILOT_INVALID`` at 1 Hz (PX4
  ``MavlinkReceiver::handle_message_heartbeat`` accepts exactly that pair from
  its own sysid as the onboard controller's heartbeat);
* ask for streams with ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511, param1 message id,
  param2 interval in us; PX4 ``MavlinkReceiver::set_message_interval``);
* keep the freshest state (ODOMETRY, else ATTITUDE_QUATERNION +
  LOCAL_POSITION_NED) and the latest vehicle status, and queue COMMAND_ACKs
  and STATUSTEXTs as :class:`LinkEvent` for the flight logic;
* send setpoints: ``SET_ACTUATOR_CONTROL_TARGET`` (139, our vehicle's documented
  extension) and ``SET_ATTITUDE_TARGET`` (82).

Liveness (issue 9, C6): the vehicle counts as there while *any* message from
its autopilot component (its sysid and compid, past the signing gate) keeps
arriving, not only its 1 Hz HEARTBEAT: two lost heartbeats in a row must not
end a flight whose 100 Hz state stream is fine. :meth:`MavLink.heartbeat_age`
is that age (the safety rules' "vehicle lost"); the HEARTBEAT alone still sets
the mode and the armed state, and :meth:`MavLink.last_heartbeat_age` is its own age.

Destinations (C5): on a ``udpin`` link pymavlink would send everything to every
address that ever sent it a datagram. We send set-points, commands and
everything else only to the vehicle's address (the source of the datagrams that
carry the vehicle's own frames); it moves only when the current one has been
silent for :data:`VEHICLE_ADDRESS_SWITCH_S` (a restarted vehicle, a proxy). Our
HEARTBEAT alone also goes to at most :data:`MAX_HEARTBEAT_PEERS` other recent
senders (forgotten after :data:`PEER_EXPIRY_S` of silence), so that a GCS or a
test port sees a live companion; a stranger gets at most one small datagram a
second, however much it sends.

Rejected input (C8, C9) is counted by reason (:meth:`MavLink.rejected_counts`):
malformed packets (bad CRC, length, truncated), signing refusals, state
messages (ODOMETRY, ATTITUDE_QUATERNION, LOCAL_POSITION_NED) from another
component than the vehicle's autopilot, in unknown frames, unusable (a zero
quaternion), or whose stamp jumps more than :data:`MAX_STAMP_JUMP_S` from the last
accepted one (a spoofed future stamp would jump the lockstep flight clock). A
warning line says so at most once per :data:`REJECT_REPORT_S`, with the count
since the last line; the flight summary has the counts of the flight.

STATUSTEXT (C14, C8): MAVLink 2 chunks a text longer than 50 characters (common.xml
STATUSTEXT ``id`` / ``chunk_seq``; PX4 ``src/modules/mavlink/streams/STATUSTEXT.hpp``
sends its long ``mavlink_log`` texts that way): chunks of one ``id`` are joined
(a chunk shorter than 50 characters is the last), at most
:data:`STATUSTEXT_MAX_PENDING` texts at a time and :data:`STATUSTEXT_MAX_CHUNKS`
chunks each; an incomplete one is handed on after :data:`STATUSTEXT_FLUSH_S`
marked ``[incomplete]``. Every text is sanitised (:func:`sanitize_text`: control
and format characters escaped, bounded length) before anyone prints it.

Signing (``signing=`` a :class:`geopid.mavlink.signing.SigningKey`, CLI ``--signing-key``): we
sign everything we send (pymavlink's signing, ``link_id`` 0, timestamp from the
wall clock) and dispatch only what :class:`geopid.mavlink.signing.Verifier` accepts from the
vehicle: correctly signed, newer than the last frame of its stream, or unsigned
RADIO_STATUS. Everything else is counted (:attr:`MavLink.signing_counters`) and
dropped before it can touch the vehicle state, the ACKs or the STATUSTEXTs. With
signing on, an address becomes the vehicle's or a heartbeat peer only once a
correctly signed frame came from it (nobody without the key can make us send to
them). Without
a key, a vehicle that signs is noticed (:attr:`MavLink.signed_frames_seen`) so
that a silent vehicle can be explained.

MAVLink units (us, ms, MAVLink enums) stay in this module; everything it hands
out is SI (:class:`companion.state_estimate.StateEstimate`).

Threads: :meth:`MavLink.pump` reads and dispatches; call it from one thread only
(the reader thread of :meth:`start_reader`, or the lockstep driver). Sending is
safe from any thread (one lock around pymavlink's packer and socket write).
"""

from __future__ import annotations

import collections
import errno
import math
import os
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY (id 331) needs MAVLink 2

from pymavlink import mavutil

mavutil.set_dialect("common")
mavlink = mavutil.mavlink

import numpy as np  # noqa: E402

from companion import console  # noqa: E402
from companion.state_estimate import AttitudePositionFuser, StateEstimate, make_state  # noqa: E402
from companion.urls import LinkUrl, UrlError, parse_url  # noqa: E402
from geopid.mavlink.signing import (  # noqa: E402
    SigningCounters,
    SigningKey,
    Verdict,
    Verifier,
    configure_sender,
    frame_info,
    refresh_timestamp,
)
from geopid.mavlink.wire import decode_frame, decoders_for  # noqa: E402
from geopid.mavlink.wire.fast_decode import mavlink2 as _mavwire_dialect  # noqa: E402
from geopid.so3 import matrix_from_quat, quat_normalize  # noqa: E402

COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1

# PX4 custom main modes (src/modules/commander/px4_custom_mode.h) and AUTO sub modes.
PX4_MAIN_MODES = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
}
PX4_AUTO_SUB_MODES = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW",
    9: "PRECLAND",
}
PX4_MAIN_OFFBOARD = 6

# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK).
TYPEMASK_ROLL_RATE_IGNORE = 1
TYPEMASK_PITCH_RATE_IGNORE = 2
TYPEMASK_YAW_RATE_IGNORE = 4
TYPEMASK_THROTTLE_IGNORE = 64
TYPEMASK_ATTITUDE_IGNORE = 128

# Destinations of a udpin link (module docstring, C5).
VEHICLE_ADDRESS_SWITCH_S = 1.0  # the vehicle's address moves only after this long without its frames (s)
MAX_HEARTBEAT_PEERS = 4  # other senders that get our HEARTBEAT
PEER_EXPIRY_S = 5.0  # a peer silent this long gets nothing more (s)

# Rejected input (C8, C9).
MAX_STAMP_JUMP_S = 1.0  # a state stamp this far (s, vehicle time) from the last accepted one is rejected...
STAMP_REANCHOR_S = 1.0  # ...unless no state was accepted for this long (s, wall): a real gap, take the new time
REJECT_REPORT_S = 1.0  # at most one "rejected input" line this often (s)

# STATUSTEXT chunks (C14).
STATUSTEXT_LEN = 50
STATUSTEXT_FLUSH_S = 1.0  # an incomplete chunked text is handed on after this long (s, wall)
STATUSTEXT_MAX_PENDING = 8
STATUSTEXT_MAX_CHUNKS = 20  # 1000 characters
TEXT_MAX_CHARS = 1000

MSG_ID = {
    "HEARTBEAT": 0,
    "SYS_STATUS": 1,
    "ATTITUDE_QUATERNION": 31,
    "LOCAL_POSITION_NED": 32,
    "EXTENDED_SYS_STATE": 245,
    "ODOMETRY": 331,
    "ACTUATOR_OUTPUT_STATUS": 375,
}

# What the vehicle sends that we read (module docstring), decoded per datagram by geopid.mavlink.wire (one
# precompiled struct each, CRC with CRC_EXTRA checked, the message object pymavlink builds; the
# signing gate still judges the raw frame) instead of pymavlink's generic parser: ODOMETRY once per
# control tick in lockstep, the rest at a few Hz. Anything else, and any datagram that is not
# exactly one good frame of these types, goes through pymavlink as before. Only when pymavlink's
# dialect here is the one geopid.mavlink.wire decodes (MAVLINK20, common).
_FAST_RX = (
    decoders_for(
        (
            mavlink.MAVLink_odometry_message,
            mavlink.MAVLink_heartbeat_message,
            mavlink.MAVLink_command_ack_message,
            mavlink.MAVLink_sys_status_message,
            mavlink.MAVLink_extended_sys_state_message,
            mavlink.MAVLink_actuator_output_status_message,
            mavlink.MAVLink_attitude_quaternion_message,
            mavlink.MAVLink_local_position_ned_message,
        )
    )
    if mavlink is _mavwire_dialect
    else {}
)


class LinkError(RuntimeError):
    """A link problem a user can act on (wrong URL, busy port, no vehicle); one-line message."""


def command_name(command: int) -> str:
    """``MAV_CMD_...`` name of a command id (or the number)."""
    entry = mavlink.enums["MAV_CMD"].get(int(command))
    return entry.name if entry is not None else f"command {command}"


def result_name(result: int) -> str:
    """``MAV_RESULT_...`` name of a COMMAND_ACK result (or the number)."""
    entry = mavlink.enums["MAV_RESULT"].get(int(result))
    return entry.name if entry is not None else f"result {result}"


def sanitize_text(text: str, limit: int = TEXT_MAX_CHARS) -> str:
    """``text`` safe to print: control and format characters escaped (``\\x1b``), at most ``limit`` characters.

    A vehicle's (or a spoofer's) STATUSTEXT must not drive the user's terminal
    (escape sequences, carriage returns, bidirectional overrides).
    """
    out = []
    for ch in text[: limit + 1]:
        if ch.isprintable():
            out.append(ch)
        else:
            o = ord(ch)
            out.append(f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}")
    clean = "".join(out)
    return clean if len(text) <= limit else clean[:limit] + "..."


def px4_mode_name(custom_mode: int) -> str:
    """PX4 flight mode of a HEARTBEAT ``custom_mode`` (``main<<16 | sub<<24``), e.g. ``AUTO.LAND``."""
    main = (int(custom_mode) >> 16) & 0xFF
    sub = (int(custom_mode) >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main, f"MODE{main}")
    if main == 4:
        name += "." + PX4_AUTO_SUB_MODES.get(sub, str(sub))
    return name


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """The autopilot's latest HEARTBEAT (plus landed state), decoded.

    Attributes:
        sysid, compid: the autopilot's MAVLink ids.
        vehicle_type: ``MAV_TYPE`` (2 = quadrotor).
        autopilot: ``MAV_AUTOPILOT`` (12 = PX4).
        base_mode: ``MAV_MODE_FLAG`` bits (128 = armed, 1 = custom mode enabled).
        custom_mode: PX4 ``main<<16 | sub<<24``.
        system_status: ``MAV_STATE`` (3 standby, 4 active, 5 critical, ...).
        received: monotonic time (s) of the heartbeat.
    """

    sysid: int
    compid: int
    vehicle_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    received: float

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def main_mode(self) -> int:
        return (self.custom_mode >> 16) & 0xFF

    @property
    def is_offboard(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self.main_mode == PX4_MAIN_OFFBOARD

    @property
    def mode_name(self) -> str:
        return px4_mode_name(self.custom_mode)

    @property
    def status_name(self) -> str:
        entry = mavlink.enums["MAV_STATE"].get(self.system_status)
        return entry.name.replace("MAV_STATE_", "") if entry is not None else str(self.system_status)


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """Something the vehicle said that the flight logic or the user must see.

    Attributes:
        kind: ``"ack"`` (COMMAND_ACK) or ``"text"`` (STATUSTEXT).
        received: monotonic time (s).
        command, result: for ``"ack"``: ``MAV_CMD`` and ``MAV_RESULT``.
        severity, text: for ``"text"``: ``MAV_SEVERITY`` (0 emergency .. 7 debug) and the text.
    """

    kind: str
    received: float
    command: int = 0
    result: int = 0
    severity: int = 6
    text: str = ""

    @property
    def accepted(self) -> bool:
        return self.kind == "ack" and self.result == mavlink.MAV_RESULT_ACCEPTED

    def describe(self) -> str:
        if self.kind == "ack":
            return f"{command_name(self.command)}: {result_name(self.result)}"
        sev = mavlink.enums["MAV_SEVERITY"].get(self.severity)
        return f"[{sev.name.replace('MAV_SEVERITY_', '') if sev else self.severity}] {self.text}"


def decode_odometry(msg: Any, received: float) -> StateEstimate | None:
    """ODOMETRY (331) to a :class:`StateEstimate`, or None if its frames are not ones we know.

    ``frame_id`` must be ``MAV_FRAME_LOCAL_NED`` (1) or ``MAV_FRAME_LOCAL_FRD`` (20):
    pose in the local frame. The linear velocity is in ``child_frame_id``:
    ``MAV_FRAME_BODY_FRD`` (12, our vehicle; rotated to NED with the pose's ``q``,
    as PX4's ``MavlinkReceiver::handle_message_odometry`` does) or the local
    frame itself (1/20, what PX4's own ODOMETRY stream sends from EKF2). Body
    rates are always body FRD. ``time_usec`` is the vehicle's time (simulated in lockstep).
    """
    if msg.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD):
        return None
    q = np.array(msg.q, dtype=float)
    v = np.array((msg.vx, msg.vy, msg.vz), dtype=float)
    if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
        v = matrix_from_quat(quat_normalize(q)) @ v
    elif msg.child_frame_id not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD):
        return None
    return make_state(
        msg.time_usec * 1e-6,
        (msg.x, msg.y, msg.z),
        v,
        q,
        (msg.rollspeed, msg.pitchspeed, msg.yawspeed),
        received,
    )


def check_port_free(url: LinkUrl) -> None:
    """Raise :class:`LinkError` if the local port a listening URL needs is taken.

    Bound without ``SO_REUSEADDR``, so any socket already there (with or
    without it) makes this fail, as it should.
    """
    if not url.listens:
        return
    kind = socket.SOCK_DGRAM if url.kind == "udpin" else socket.SOCK_STREAM
    try:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind((url.host, url.port))
    except socket.gaierror:
        raise LinkError(f"{url}: cannot resolve host {url.host!r}") from None
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise LinkError(
                f"{url}: port {url.port} is already in use (another companion, MAVSDK or a GCS listening there?)"
            ) from None
        if exc.errno == errno.EADDRNOTAVAIL:
            raise LinkError(f"{url}: {url.host} is not an address of this machine") from None
        raise LinkError(f"{url}: cannot listen there: {exc.strerror}") from None


class MavLink:
    """A MAVLink 2 connection to one autopilot (see the module docstring).

    Args:
        url: connection URL (:mod:`companion.urls`), e.g. ``"udpin://0.0.0.0:14540"``.
        component: our component id (191, onboard computer).
        heartbeat_hz: rate of our HEARTBEAT (1 Hz, MAVLink's recommendation).
        signing: MAVLink 2 signing key (module docstring), or None.
    """

    def __init__(
        self, url: str, component: int = COMPANION_COMPID, heartbeat_hz: float = 1.0, signing: SigningKey | None = None
    ) -> None:
        try:
            self.url: LinkUrl = parse_url(url)
        except UrlError as exc:
            raise LinkError(str(exc)) from None
        self.component = int(component)
        self.heartbeat_hz = float(heartbeat_hz)
        self._conn: Any = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._fuser = AttitudePositionFuser()
        self.vehicle: VehicleStatus | None = None
        self.latest_state: StateEstimate | None = None
        self.state_count = 0
        self.odometry_seen = False
        self.landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.sys_status: Any = None
        self.actuator_outputs: tuple[float, tuple[float, ...]] | None = None
        self.events: collections.deque[LinkEvent] = collections.deque(maxlen=1000)
        self.on_state: Callable[[StateEstimate], None] | None = None
        self.boot_time = time.monotonic()
        self.bad_packets = 0
        self.signing = signing
        self.verifier: Verifier | None = None
        self.signed_frames_seen = 0
        self._last_src: Any = None
        # C6: monotonic time (s) of the last message from the vehicle's autopilot component.
        self.vehicle_heard = -math.inf
        # C5: where we send (udpin), see the module docstring.
        self.vehicle_address: Any = None
        self._vehicle_address_heard = -math.inf
        self._peers: collections.OrderedDict[Any, float] = collections.OrderedDict()
        self._peer_lock = threading.Lock()
        # C8, C9: rejected input by reason (malformed packets stay in bad_packets).
        self._rejected: collections.Counter[str] = collections.Counter()
        self._reported: dict[str, int] = {}
        self._reported_total = 0
        self._report_at = -math.inf
        # C7: arrival times (monotonic s) of the vehicle's messages by id, for stream rates.
        self._arrivals: dict[int, collections.deque[float]] = {}
        # C14: chunked STATUSTEXTs being joined, by (sysid, compid, id).
        self._chunks: dict[tuple[int, int, int], _PendingText] = {}

    # -- connection -------------------------------------------------------------------

    def open(self) -> MavLink:
        """Open the connection (binds or connects); raises :class:`LinkError`."""
        check_port_free(self.url)
        try:
            kwargs: dict[str, Any] = {"source_system": 1, "source_component": self.component}
            if self.url.kind == "serial":
                kwargs["baud"] = self.url.baud
            if self.url.kind == "tcpout":
                kwargs["retries"] = 0
            self._conn = mavutil.mavlink_connection(self.url.pymavlink, **kwargs)
        except socket.gaierror:
            raise LinkError(f"{self.url}: cannot resolve host {self.url.host!r}") from None
        except ConnectionRefusedError:
            raise LinkError(f"{self.url}: connection refused (no TCP server there)") from None
        except OSError as exc:
            raise LinkError(f"{self.url}: cannot open: {exc.strerror or exc}") from None
        except Exception as exc:  # pymavlink raises bare exceptions for some device errors
            raise LinkError(f"{self.url}: cannot open: {exc}") from None
        self._conn.mav.robust_parsing = True
        if self.signing is not None:
            configure_sender(self._conn.mav, self.signing, link_id=0)
            self.verifier = Verifier(self.signing)
        if self.url.kind == "udpin":
            self._pin_udp_destinations()
        return self

    def _pin_udp_destinations(self) -> None:
        """udpin: read and send datagrams ourselves, to the vehicle only (module docstring, C5).

        pymavlink's ``mavudp.recv`` adds every sender to ``clients`` and
        ``mavudp.write`` sends everything to all of them. Our ``recv`` records the
        sender of each datagram; :meth:`_dispatch` makes it the vehicle's address
        when the datagram carried the vehicle's frame. While the parser still holds
        a whole frame, no new datagram is read, so each frame is attributed to the
        datagram it came in.
        """
        conn = self._conn

        def recv(n: int | None = None) -> bytes | str:
            mav = conn.mav
            if mav.buf_len() >= max(mav.expected_length, 8):
                return b""  # parse what is buffered first (its sender is _last_src)
            try:
                data, addr = conn.port.recvfrom(65535)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return ""
                raise
            self._last_src = addr
            if self.verifier is None and addr != self.vehicle_address:
                self._note_peer(addr)
            return data

        def write(buf: bytes) -> None:
            dest = self.vehicle_address
            targets = [] if dest is None else [dest]
            if _is_heartbeat(buf):
                targets += [a for a in self._live_peers() if a != dest]
            for addr in targets:
                try:
                    conn.port.sendto(buf, addr)
                except OSError:
                    pass  # e.g. ECONNREFUSED while a peer is down; pymavlink ignores these too

        conn.recv = recv
        conn.write = write

    def _note_peer(self, addr: Any) -> None:
        """A sender that gets our HEARTBEAT (bounded, most recent kept)."""
        with self._peer_lock:
            peers = self._peers
            peers[addr] = time.monotonic()
            peers.move_to_end(addr)
            while len(peers) > MAX_HEARTBEAT_PEERS:
                peers.popitem(last=False)

    def _live_peers(self) -> list[Any]:
        limit = time.monotonic() - PEER_EXPIRY_S
        with self._peer_lock:
            for addr in [a for a, t in self._peers.items() if t < limit]:
                del self._peers[addr]
            return list(self._peers)

    def _trust_source(self) -> None:
        """Signing: a verified sender may get our HEARTBEAT."""
        addr = self._last_src
        if addr is not None and self.url.kind == "udpin" and addr != self.vehicle_address:
            self._note_peer(addr)

    def _heard_vehicle(self, now: float) -> None:
        """A frame of the vehicle's autopilot component arrived (liveness, and its address on udpin)."""
        self.vehicle_heard = now
        addr = self._last_src
        if addr is None or self.url.kind != "udpin":
            return
        if addr == self.vehicle_address:
            self._vehicle_address_heard = now
        elif self.vehicle_address is None or now - self._vehicle_address_heard > VEHICLE_ADDRESS_SWITCH_S:
            self.vehicle_address = addr
            self._vehicle_address_heard = now
            with self._peer_lock:
                self._peers.pop(addr, None)

    @property
    def signing_counters(self) -> SigningCounters | None:
        """Frames from the vehicle by signing verdict (None when signing is off)."""
        return None if self.verifier is None else self.verifier.counters

    def close(self) -> None:
        """Stop the threads and close the socket (idempotent)."""
        self._stop.set()
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:
                pass
            self._conn = None

    def __enter__(self) -> MavLink:
        return self.open() if self._conn is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._conn is not None

    def forget_vehicle(self) -> None:
        """Drop what we know about the vehicle (after a loss), keep the socket."""
        self.vehicle = None
        self.latest_state = None
        self.odometry_seen = False
        self.vehicle_heard = -math.inf
        self.vehicle_address = None
        self._fuser = AttitudePositionFuser()

    def now(self) -> float:
        """The link's clock: ``time.monotonic()`` (s)."""
        return time.monotonic()

    def heartbeat_age(self, now: float | None = None) -> float:
        """Seconds since the vehicle's autopilot last spoke: its HEARTBEAT or any other message (inf if never).

        The liveness the safety rules judge "vehicle lost" by (module docstring, C6).
        """
        if self.vehicle is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self.vehicle_heard

    def last_heartbeat_age(self, now: float | None = None) -> float:
        """Seconds since the vehicle's last HEARTBEAT itself (inf if never)."""
        v = self.vehicle
        return math.inf if v is None else (time.monotonic() if now is None else now) - v.received

    def stream_rate(self, msg_id: int, window_s: float = 1.0, now: float | None = None) -> float:
        """Rate (Hz) at which message ``msg_id`` arrived from the vehicle over the last ``window_s`` s.

        Counts at most the last 64 arrivals, so rates above ``64 / window_s`` are
        estimated from the span of those 64.
        """
        q = self._arrivals.get(int(msg_id))
        if not q:
            return 0.0
        t = time.monotonic() if now is None else now
        arrivals = list(q)  # one C call: atomic against the reader thread's appends
        times = [x for x in arrivals if x > t - window_s]
        if len(arrivals) == q.maxlen and len(times) == len(arrivals) and times[-1] > times[0]:
            return (len(times) - 1) / (times[-1] - times[0])  # all 64 inside the window: their span
        return len(times) / window_s

    def rejected_counts(self) -> dict[str, int]:
        """Rejected input since the link opened, by reason (module docstring); reasons with 0 left out."""
        out = {"malformed packets": self.bad_packets, **self._rejected}
        c = self.signing_counters
        if c is not None:
            out["signing"] = c.rejected
        return {k: int(v) for k, v in out.items() if v}

    def _reject(self, reason: str) -> None:
        self._rejected[reason] += 1

    def state_age(self, now: float | None = None) -> float:
        """Seconds since the last state sample arrived (inf if never)."""
        s = self.latest_state
        return math.inf if s is None else (time.monotonic() if now is None else now) - s.received

    # -- receiving ----------------------------------------------------------------------

    def pump(self, timeout: float = 0.0, max_messages: int = 500) -> list[StateEstimate]:
        """Read and dispatch what has arrived; wait up to ``timeout`` (s) for the first byte.

        Returns the new state samples, oldest first.
        """
        conn = self._conn
        if conn is None:
            raise LinkError("link is not open")
        states: list[StateEstimate] = []
        if timeout > 0.0:
            try:
                conn.select(timeout)
            except (OSError, ValueError):
                return states
        per_datagram = isinstance(conn, mavutil.mavudp)
        for _ in range(max_messages):
            try:
                msg = self._next_message(conn, per_datagram)
            except OSError as exc:
                if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ECONNRESET):
                    self.bad_packets += 1
                break
            except Exception:  # pymavlink on bytes it cannot make sense of: drop them, go on
                self.bad_packets += 1
                continue
            if msg is None:
                break
            if not self._signature_ok(msg):
                continue
            try:
                st = self._dispatch(msg)
            except Exception:  # a well-formed frame with fields we cannot use (e.g. a zero quaternion)
                self._reject(f"unusable {msg.get_type()}")
                continue
            if st is not None:
                states.append(st)
        now = time.monotonic()
        if self._chunks:
            self._flush_texts(now)
        if now - self._report_at >= REJECT_REPORT_S:
            self._report_rejections(now)
        return states

    def _report_rejections(self, now: float) -> None:
        """One warning line with what was rejected since the last one (at most every REJECT_REPORT_S)."""
        # Called on every pump: the counts only grow, so an unchanged total means nothing new to
        # report, without building the per-reason dictionaries (once per lockstep tick otherwise).
        c = self.signing_counters
        total = self.bad_packets + sum(self._rejected.values()) + (c.rejected if c is not None else 0)
        if total == self._reported_total:
            return
        counts = self.rejected_counts()
        new = {k: v - self._reported.get(k, 0) for k, v in counts.items() if v > self._reported.get(k, 0)}
        if not new:
            return
        self._reported = counts
        self._reported_total = total
        self._report_at = now
        what = ", ".join(f"{n} {k}" for k, n in sorted(new.items()))
        console.warn(
            f"rejected input from {self.url}: {sum(new.values())} since the last report ({what}); "
            f"{sum(counts.values())} in all"
        )

    def _next_message(self, conn: Any, per_datagram: bool) -> Any:
        """The next message, or None when nothing more has arrived.

        On UDP each datagram is parsed on its own, as the vehicle's link does
        (``sim_bridge/link.py``): pymavlink's UDP reader appends every datagram
        to one byte stream, so the remains of a truncated or corrupt frame would
        swallow the start of the next datagram (a lost ODOMETRY each time).
        Complete messages left in the parser from the last datagram come first;
        an incomplete remainder is dropped and counted in ``bad_packets``.
        """
        if not per_datagram:
            return conn.recv_msg()
        mav = conn.mav
        if mav.buf_len() > 0:
            msg = mav.parse_char(b"")
            if msg is not None:
                conn.post_message(msg)
                return msg
            self._drop_partial_frame(mav)
        # pymavlink mavudp.recv_msg (mavutil.py), with geopid.mavlink.wire's decode first for the hot types.
        # A fast-decoded message skips mavfile.post_message (pymavlink's per-connection message
        # table and loss count, which nothing here reads).
        data = conn.recv()
        if not data:
            return None
        if conn.first_byte:
            conn.auto_mavlink_version(data)
        msg = decode_frame(data, _FAST_RX)
        if msg is not None:
            return msg
        msg = mav.parse_char(data)
        if msg is not None:
            conn.post_message(msg)
        elif mav.buf_len() > 0:
            self._drop_partial_frame(mav)
        return msg

    def _drop_partial_frame(self, mav: Any) -> None:
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        self.bad_packets += 1

    def _signature_ok(self, msg: Any) -> bool:
        """The signing gate (module docstring); True: dispatch ``msg``."""
        if msg.get_type() == "BAD_DATA":
            return True  # counted by _dispatch
        if self.verifier is None:
            if self.signed_frames_seen == 0 and msg.get_type() == "HEARTBEAT":  # 1 Hz: no cost
                info = frame_info(bytes(msg.get_msgbuf()))
                if info is not None and info.signed:
                    self.signed_frames_seen += 1
            return True
        verdict = self.verifier.check(msg.get_msgbuf())
        if verdict is Verdict.ACCEPTED:
            self._trust_source()
        return verdict.ok

    def signing_hint(self) -> str:
        """Why a vehicle may not answer, as far as signing can explain it ("" if it cannot)."""
        c = self.signing_counters
        if c is not None and c.rejected and c.accepted == 0:
            return (
                f" (signing: {c.describe()} from {self.url}; is the vehicle using the same "
                "--signing-key, or any key at all?)"
            )
        if c is None and self.signed_frames_seen:
            return " (the vehicle signs its messages: give the companion its --signing-key)"
        return ""

    def _dispatch(self, msg: Any) -> StateEstimate | None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.bad_packets += 1
            return None
        now = time.monotonic()
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype == "HEARTBEAT":
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return None  # a GCS, another companion, a camera ...
            v = self.vehicle
            if v is None or (v.sysid == src_sys and v.compid == src_comp):
                self.vehicle = VehicleStatus(
                    src_sys,
                    src_comp,
                    msg.type,
                    msg.autopilot,
                    msg.base_mode,
                    msg.custom_mode,
                    msg.system_status,
                    now,
                )
                if v is None:
                    self._conn.mav.srcSystem = src_sys  # our sysid = the vehicle's (CONTRACTS)
                self._heard_vehicle(now)
            return None
        v = self.vehicle
        if v is None or src_sys != v.sysid:
            return None
        own = src_comp == v.compid
        if own:
            self._heard_vehicle(now)
            q = self._arrivals.get(msg.get_msgId())
            if q is None:
                q = self._arrivals[msg.get_msgId()] = collections.deque(maxlen=64)
            q.append(now)
        if mtype == "ODOMETRY":
            if not own:
                self._reject("state from another component")  # C9: only the autopilot's state flies us
                return None
            st = decode_odometry(msg, now)
            if st is None:
                self._reject("state in unknown frames")
                return None
            self.odometry_seen = True
            return self._new_state(st)
        if mtype == "ATTITUDE_QUATERNION":
            if self.odometry_seen:
                return None
            if not own:
                self._reject("state from another component")
                return None
            st = self._fuser.attitude(
                msg.time_boot_ms * 1e-3,
                np.array((msg.q1, msg.q2, msg.q3, msg.q4)),
                np.array((msg.rollspeed, msg.pitchspeed, msg.yawspeed)),
                now,
            )
            return self._new_state(st) if st is not None else None
        if mtype == "LOCAL_POSITION_NED":
            if not own:
                self._reject("state from another component")
                return None
            self._fuser.position(
                msg.time_boot_ms * 1e-3, np.array((msg.x, msg.y, msg.z)), np.array((msg.vx, msg.vy, msg.vz))
            )
            return None
        if mtype == "COMMAND_ACK":
            if msg.target_system in (0, self._conn.mav.srcSystem) and msg.target_component in (0, self.component):
                self.events.append(LinkEvent("ack", now, command=msg.command, result=msg.result))
            return None
        if mtype == "STATUSTEXT":
            self._statustext(msg, src_sys, src_comp, now)
            return None
        if mtype == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
            return None
        if mtype == "SYS_STATUS":
            self.sys_status = msg
            return None
        if mtype == "ACTUATOR_OUTPUT_STATUS":
            self.actuator_outputs = (msg.time_usec * 1e-6, tuple(msg.actuator[: msg.active]))
            return None
        return None

    def _statustext(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        """One STATUSTEXT (chunk): queue the text, or join it with its other chunks (module docstring)."""
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
        text = text.split("\x00", 1)[0]
        text_id = int(getattr(msg, "id", 0) or 0)
        if text_id == 0:  # common.xml: "the only chunk in the sequence ... emitted immediately"
            self._emit_text(msg.severity, text, now)
            return
        seq = int(getattr(msg, "chunk_seq", 0) or 0)
        if seq >= STATUSTEXT_MAX_CHUNKS:
            self._reject("statustext chunks beyond the limit")
            return
        key = (src_sys, src_comp, text_id)
        p = self._chunks.get(key)
        if p is not None and seq in p.parts:  # the id came round again: a new text
            self._flush_text(key)
            p = None
        if p is None:
            if len(self._chunks) >= STATUSTEXT_MAX_PENDING:
                self._flush_text(min(self._chunks, key=lambda k: self._chunks[k].since))
            p = self._chunks[key] = _PendingText(msg.severity, now)
        p.parts[seq] = text
        # common.xml: a null in the text marks the last chunk (pymavlink cuts there, one character per byte)
        if len(text) < STATUSTEXT_LEN:
            p.last = seq if p.last is None else min(p.last, seq)
        if p.last is not None and all(k in p.parts for k in range(p.last + 1)):
            del self._chunks[key]
            self._emit_text(p.severity, "".join(p.parts[k] for k in range(p.last + 1)), now)

    def _flush_text(self, key: tuple[int, int, int]) -> None:
        p = self._chunks.pop(key)
        joined = "".join(p.parts.get(k, "...") for k in range(max(p.parts) + 1))
        self._emit_text(p.severity, joined + " [incomplete]", time.monotonic())

    def _flush_texts(self, now: float) -> None:
        for key in [k for k, p in self._chunks.items() if now - p.since > STATUSTEXT_FLUSH_S]:
            self._flush_text(key)

    def _emit_text(self, severity: int, text: str, now: float) -> None:
        self.events.append(LinkEvent("text", now, severity=int(severity), text=sanitize_text(text)))

    def _new_state(self, st: StateEstimate) -> StateEstimate | None:
        last = self.latest_state
        if (
            last is not None
            and abs(st.t - last.t) > MAX_STAMP_JUMP_S
            and st.received - last.received < STAMP_REANCHOR_S
        ):
            # C9: a state far from the stream's time while the stream is alive is not the vehicle's
            # (a spoofed stamp would jump the lockstep flight clock and every later tick would be ignored).
            self._reject("state stamp jump")
            return None
        self.latest_state = st
        self.state_count += 1
        cb = self.on_state
        if cb is not None:
            cb(st)
        return st

    def drain_events(self) -> list[LinkEvent]:
        """Every queued :class:`LinkEvent`, oldest first (thread-safe)."""
        out: list[LinkEvent] = []
        while True:
            try:
                out.append(self.events.popleft())
            except IndexError:
                return out

    def wait_vehicle(self, timeout: float, should_stop: Callable[[], bool] | None = None) -> VehicleStatus:
        """Pump until the autopilot's HEARTBEAT arrives; raise :class:`LinkError` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        last_hb = 0.0
        while self.vehicle is None:
            now = time.monotonic()
            if now >= deadline:
                hint = self.signing_hint() or (
                    " (is the vehicle running and sending there? PX4 SITL instance i sends to 14540+i)"
                )
                raise LinkError(f"no vehicle heartbeat on {self.url} within {timeout:g} s{hint}")
            if should_stop is not None and should_stop():
                raise LinkError("stopped while waiting for the vehicle")
            if now - last_hb >= 1.0:
                self.send_heartbeat()  # a udpout/tcp peer learns our address from it
                last_hb = now
            self.pump(timeout=min(0.1, deadline - now))
        return self.vehicle

    # -- reader / heartbeat threads -----------------------------------------------------------

    def start_reader(self) -> None:
        """Pump in a background thread until :meth:`close` (real-time mode)."""

        def run() -> None:
            while not self._stop.is_set() and self._conn is not None:
                try:
                    self.pump(timeout=0.05)
                except LinkError:
                    return
                except Exception:  # a malformed packet must not kill the reader
                    self.bad_packets += 1

        th = threading.Thread(target=run, name="mavlink-reader", daemon=True)
        th.start()
        self._threads.append(th)

    def start_heartbeat(self) -> None:
        """Send our HEARTBEAT at ``heartbeat_hz`` from a background thread until :meth:`close`."""
        period = 1.0 / self.heartbeat_hz

        def run() -> None:
            while not self._stop.is_set():
                self.send_heartbeat()
                self._stop.wait(period)

        th = threading.Thread(target=run, name="mavlink-heartbeat", daemon=True)
        th.start()
        self._threads.append(th)

    # -- sending --------------------------------------------------------------------------

    def _send(self, fn_name: str, *args: Any) -> bool:
        conn = self._conn
        if conn is None:
            return False
        with self._send_lock:
            try:
                if self.verifier is not None:
                    refresh_timestamp(conn.mav)  # signing timestamps follow the wall clock
                getattr(conn.mav, fn_name)(*args)
                return True
            except OSError:
                return False  # e.g. ECONNREFUSED on udpout while the peer is down

    @property
    def target(self) -> tuple[int, int]:
        """(sysid, compid) of the autopilot, (1, 1) before it is known."""
        v = self.vehicle
        return (v.sysid, v.compid) if v is not None else (1, AUTOPILOT_COMPID)

    def send_heartbeat(self) -> bool:
        """Our HEARTBEAT: onboard controller, no autopilot, active."""
        return self._send(
            "heartbeat_send",
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )

    def command_long(self, command: int, params: Sequence[float] = (), confirmation: int = 0) -> bool:
        """COMMAND_LONG to the autopilot; the ACK arrives as a :class:`LinkEvent`."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        sysid, compid = self.target
        return self._send("command_long_send", sysid, compid, int(command), int(confirmation), *p[:7])

    def request_message_interval(self, msg_id: int, interval_us: float) -> bool:
        """``MAV_CMD_SET_MESSAGE_INTERVAL``: stream ``msg_id`` every ``interval_us`` us (-1 stops it)."""
        return self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us))

    def send_actuator_controls(self, controls: Sequence[float], time_usec: int) -> bool:
        """SET_ACTUATOR_CONTROL_TARGET group 0: rotor commands ``u`` in [0, 1] (our extension).

        ``time_usec``: the vehicle time of the state this answers (the lockstep stamp).
        """
        c = [float(x) for x in controls][:8]
        c += [0.0] * (8 - len(c))
        sysid, compid = self.target
        return self._send("set_actuator_control_target_send", int(time_usec), 0, sysid, compid, c)

    def send_attitude_target(
        self, time_boot_ms: int, q: Sequence[float], body_rates: Sequence[float], thrust: float, type_mask: int
    ) -> bool:
        """SET_ATTITUDE_TARGET: ``q`` (w, x, y, z) body FRD to NED, body rates (rad/s), thrust 0..1 along -z."""
        sysid, compid = self.target
        return self._send(
            "set_attitude_target_send",
            int(time_boot_ms) & 0xFFFFFFFF,
            sysid,
            compid,
            int(type_mask),
            [float(x) for x in q],
            float(body_rates[0]),
            float(body_rates[1]),
            float(body_rates[2]),
            float(thrust),
        )

    def time_boot_ms(self) -> int:
        """Our boot clock in ms (the stamp of real-time SET_ATTITUDE_TARGET)."""
        return int((time.monotonic() - self.boot_time) * 1000.0)


def _is_heartbeat(buf: bytes) -> bool:
    """Whether a packed MAVLink 1/2 frame is a HEARTBEAT (message id 0)."""
    if len(buf) >= 10 and buf[0] == 0xFD:
        return buf[7] == 0 and buf[8] == 0 and buf[9] == 0
    return len(buf) >= 6 and buf[0] == 0xFE and buf[5] == 0


@dataclass
class _PendingText:
    """A chunked STATUSTEXT being joined: severity, when its first chunk came (monotonic s), chunks by seq."""

    severity: int
    since: float
    parts: dict[int, str] = field(default_factory=dict)
    last: int | None = None


@dataclass
class StreamRequest:
    """A stream we ask for: message name and rate (Hz)."""

    name: str
    hz: float
    msg_id: int = field(init=False)

    def __post_init__(self) -> None:
        self.msg_id = MSG_ID[self.name]

    @property
    def interval_us(self) -> float:
        return 1e6 / self.hz
