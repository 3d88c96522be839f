"""Companion reliability under bad input and link faults (issue 9; docs/reliability.md "Found", C4-C14).

Two kinds of test, both over real UDP on 127.0.0.1:

* the link (:class:`companion.link.MavLink`) and the stream set-up against a
  scripted vehicle double (:class:`Double`, a PX4-like autopilot in a thread:
  heartbeats, streams, ACKs, each switchable) and strangers sending to the
  companion's port;
* flights of the real processes (``sim-bridge`` and ``companion``), with a
  message-aware relay (:class:`Relay`) between them where a test must drop one
  kind of message (the vehicle's HEARTBEATs, its ODOMETRY) or see what the
  companion sends, and a ground station (``MavWatch``) on the vehicle's GCS link.

Each test names the bug it shows; each failed before the fix it names.
"""

from __future__ import annotations

import io
import math
import os
import select
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as m

from companion import console
from companion.daemon import ControlServer, ctl
from companion.flight import Flight
from companion.link import (
    MAX_HEARTBEAT_PEERS,
    STATUSTEXT_MAX_PENDING,
    TEXT_BURST,
    LinkEvent,
    MavLink,
    sanitize_text,
)
from companion.outputs import OutputMode
from companion.safety import SafetyConfig, SafetyMonitor, Verdict
from companion.sequencer import SequencerConfig
from companion.session import SessionError, setup_streams
from geopid.lab.link_faults import wait_until
from geopid.mavlink import px4_modes

OFFBOARD = px4_modes.encode_custom_mode(px4_modes.MAIN_OFFBOARD)
SET_MESSAGE_INTERVAL = m.MAV_CMD_SET_MESSAGE_INTERVAL

NAN21 = [math.nan] * 21


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _parse(data: bytes) -> list[Any]:
    """The MAVLink messages of one datagram (a fresh parser each time)."""
    p = m.MAVLink(None)
    p.robust_parsing = True
    try:
        return [x for x in (p.parse_buffer(data) or []) if x.get_type() != "BAD_DATA"]
    except Exception:
        return []


def _wait(pred: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    return wait_until(pred, timeout, step)


class Double:
    """A PX4-like autopilot in a thread, sending to the companion's port (sysid, compid as given).

    Switches: ``heartbeats`` (5 Hz), ``streams`` (message name -> Hz: ODOMETRY,
    EXTENDED_SYS_STATE, SYS_STATUS), ``ignore_511`` (this many SET_MESSAGE_INTERVAL
    go unanswered), ``never_ack`` (none answered). Records what it receives.
    """

    def __init__(self, port: int, sysid: int = 3, compid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", port)
        self.mav = m.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.heartbeats = True
        self.streams: dict[str, float] = {}
        self.ignore_511 = 0
        self.never_ack = False
        self.received: list[Any] = []
        self.t0 = time.monotonic()
        self._due: dict[str, float] = {}
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def send(self, msg: Any) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), self.dest)

    def odometry(self, t_usec: int, compid_mav: Any = None) -> Any:
        return m.MAVLink_odometry_message(
            t_usec,
            m.MAV_FRAME_LOCAL_NED,
            m.MAV_FRAME_LOCAL_NED,
            0.0,
            0.0,
            -2.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            NAN21,
            NAN21,
        )

    def _stream(self, name: str) -> Any:
        t = time.monotonic() - self.t0
        if name == "ODOMETRY":
            return self.odometry(int(t * 1e6))
        if name == "EXTENDED_SYS_STATE":
            return m.MAVLink_extended_sys_state_message(0, m.MAV_LANDED_STATE_ON_GROUND)
        return m.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeats and now >= next_hb:
                self.send(
                    m.MAVLink_heartbeat_message(
                        m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 1, OFFBOARD, m.MAV_STATE_STANDBY, 3
                    )
                )
                next_hb = now + 0.2
            for name, hz in list(self.streams.items()):
                if now >= self._due.get(name, 0.0):
                    self.send(self._stream(name))
                    self._due[name] = max(self._due.get(name, now) + 1.0 / hz, now - 0.05)
            r, _, _ = select.select([self.sock], [], [], 0.001)
            if not r:
                continue
            data, _ = self.sock.recvfrom(65535)
            for msg in _parse(data):
                self.received.append(msg)
                if msg.get_type() == "COMMAND_LONG":
                    if msg.command == SET_MESSAGE_INTERVAL and (self.never_ack or self.ignore_511 > 0):
                        self.ignore_511 -= 1
                        continue
                    self.send(
                        m.MAVLink_command_ack_message(msg.command, 0, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
                    )

    def count(self, mtype: str, **fields: float) -> int:
        return sum(
            1
            for x in list(self.received)
            if x.get_type() == mtype and all(getattr(x, k) == v for k, v in fields.items())
        )

    def close(self) -> None:
        self._stop.set()
        self._th.join(2.0)
        self.sock.close()


class Stranger:
    """Someone else who sends to the companion's port and records what comes back."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.dest = ("127.0.0.1", port)
        self.got: list[str] = []

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def read(self) -> list[str]:
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                return self.got
            self.got += [x.get_type() for x in _parse(data)]


@pytest.fixture
def linked():
    port = _free_udp_port()
    link = MavLink(f"udpin://127.0.0.1:{port}").open()
    double = Double(port)
    try:
        link.wait_vehicle(3.0)
        yield link, double, port
    finally:
        double.close()
        link.close()


@pytest.fixture
def captured_console():
    buf = io.StringIO()
    console.configure(stream=buf)
    try:
        yield buf
    finally:
        console.flush()
        console.configure()


# -- C6: liveness is any message from the autopilot -------------------------------------------------


def test_c6_liveness_counts_any_autopilot_message(linked) -> None:
    link, double, port = linked
    link.start_reader()
    safety = SafetyMonitor(SafetyConfig(heartbeat_timeout_s=1.0))
    double.streams = {"ODOMETRY": 50.0}
    double.heartbeats = False
    time.sleep(1.5)
    # No HEARTBEAT for 1.5 s, the state stream fine: the vehicle is there.
    assert link.last_heartbeat_age() > 1.3
    assert link.heartbeat_age() < 0.3
    assert safety.check(0.0, link.heartbeat_age()) is Verdict.OK
    # Only others speak now (another component of the vehicle, another system): the vehicle is lost.
    double.streams = {}
    others = [Double(port, sysid=3, compid=2), Double(port, sysid=9, compid=1)]
    try:
        for o in others:
            o.streams = {"ODOMETRY": 50.0}
        time.sleep(1.5)
        assert link.heartbeat_age() > 1.3
        assert safety.check(0.0, link.heartbeat_age()) is Verdict.HEARTBEAT_LOST
        assert link.vehicle.sysid == 3 and link.vehicle.compid == 1 and link.vehicle.mode_name == "OFFBOARD"
    finally:
        for o in others:
            o.close()


# -- C7: stream set-up with a time budget, and "already arriving" ---------------------------------


@pytest.mark.parametrize("lockstep", [False, True])
def test_c7_stream_setup_outlasts_unanswered_requests(linked, lockstep: bool) -> None:
    link, double, _ = linked
    double.ignore_511 = 4  # the old set-up gave up after 3
    setup_streams(link, 100.0, lockstep=lockstep)
    odometry, sys_status = m.MAVLINK_MSG_ID_ODOMETRY, m.MAVLINK_MSG_ID_SYS_STATUS
    assert double.count("COMMAND_LONG", command=SET_MESSAGE_INTERVAL, param1=odometry) >= 5
    assert double.count("COMMAND_LONG", command=SET_MESSAGE_INTERVAL, param1=sys_status) >= 1  # and the next ones


def test_c7_stream_arriving_counts_without_ack(linked) -> None:
    link, double, _ = linked
    double.never_ack = True
    double.streams = {"ODOMETRY": 100.0, "EXTENDED_SYS_STATE": 5.0, "SYS_STATUS": 2.0}
    time.sleep(2.2)  # SYS_STATUS' rate is judged over 4 of its periods
    t0 = time.monotonic()
    setup_streams(link, 100.0, lockstep=False)
    assert time.monotonic() - t0 < 4.5  # well inside the 3 x 5 s budget: taken as arriving
    # In lockstep the interval is the tick: without the ACK it is not set up.
    with pytest.raises(SessionError, match="did not answer SET_MESSAGE_INTERVAL for ODOMETRY within 5 s"):
        setup_streams(link, 100.0, lockstep=True)


# -- C14 + C8: STATUSTEXT chunks joined, sanitised, bounded; rejected input visible -----------------


def _statustext(double: Double, text: bytes, text_id: int, seq: int, severity: int = 4) -> None:
    double.send(m.MAVLink_statustext_message(severity, text, text_id, seq))


def _texts(link: MavLink, n: int, timeout: float = 3.0) -> list[LinkEvent]:
    got: list[LinkEvent] = []

    def more() -> bool:
        link.pump(timeout=0.02)
        got.extend(e for e in link.drain_events() if e.kind == "text")
        return len(got) >= n

    assert _wait(more, timeout, step=0.0), [e.text for e in got]
    return got


def test_c14_statustext_chunks_joined_and_sanitised(linked) -> None:
    link, double, _ = linked
    long = (
        "Preflight Fail: \x1b[31mAccel 0 uncalibrated\x1b[0m, run the sensor calibration "
        "in QGroundControl before arming again\r"
    )
    raw = long.encode()
    chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
    assert len(chunks) == 3 and len(chunks[-1]) < 50
    for seq in (1, 0, 2):  # out of order on the wire
        _statustext(double, chunks[seq], 7, seq)
    ev = _texts(link, 1)[0]
    assert ev.text == sanitize_text(long)
    assert "\x1b" not in ev.text and "\r" not in ev.text and "\\x1b[31m" in ev.text and ev.severity == 4
    # one chunk only (id 0): at once; an incomplete chunked text: handed on after the flush time
    _statustext(double, b"short one", 0, 0)
    assert _texts(link, 1)[0].text == "short one"
    _statustext(double, b"x" * 50, 9, 0)
    t0 = time.monotonic()
    ev = _texts(link, 1, timeout=3.0)[0]
    assert ev.text == "x" * 50 + " [incomplete]" and time.monotonic() - t0 >= 0.9


def test_c14_pending_chunks_bounded(linked) -> None:
    link, double, _ = linked
    for i in range(30):  # 30 long texts whose last chunk never comes
        _statustext(double, b"y" * 50, 100 + i, 0)
    seen = 0
    texts: list[str] = []
    deadline = time.monotonic() + 4.0
    while len(texts) < 30 and time.monotonic() < deadline:
        link.pump(timeout=0.02)
        seen = max(seen, len(link.rx.texts.pending))
        texts += [e.text for e in link.drain_events() if e.kind == "text"]
    assert seen <= STATUSTEXT_MAX_PENDING
    assert len(texts) == 30 and all(t.endswith("[incomplete]") for t in texts)


def test_c8_vehicle_texts_printed_at_bounded_rate(captured_console) -> None:
    from geopid.scenario import load_scenario
    from mixer.airframe import default_airframe

    sc = load_scenario("hover")
    flight = Flight(sc, default_airframe(), OutputMode.MOTORS, 0.01, SequencerConfig(duration=1.0), SafetyMonitor())
    t = time.monotonic()
    for i in range(200):
        flight.handle_event(LinkEvent("text", t, severity=4, text=f"Rejected set-point {i}"))
    flight.handle_event(LinkEvent("text", t + 10.0, severity=4, text="later"))
    console.flush()
    lines = [x for x in captured_console.getvalue().splitlines() if "vehicle says" in x]
    assert len(lines) == TEXT_BURST + 1
    assert lines[-1].endswith(f"later ({200 - TEXT_BURST} more not shown)")
    r = flight.finish()
    assert r.texts_not_shown == 200 - TEXT_BURST and len(r.warnings) <= 101


def test_c8_rejected_input_logged_at_bounded_rate(linked, captured_console) -> None:
    link, double, port = linked
    link.start_reader()
    junk = Stranger(port)
    frame = bytearray(m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(m.MAVLink(None, 3, 1)))
    frame[-1] ^= 0xFF  # a bad CRC
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.5:
        for _ in range(20):
            junk.send(bytes(frame))
        time.sleep(0.01)
    time.sleep(1.2)
    elapsed = time.monotonic() - t0
    console.flush()
    lines = [x for x in captured_console.getvalue().splitlines() if "rejected input" in x]
    assert 2 <= len(lines) <= elapsed / 1.0 + 1, lines  # at most one a second
    total = link.rejected_counts()["malformed packets"]
    assert total >= 1000
    assert lines[-1].endswith(f"{total} in all"), (lines[-1], total)


# -- C5: set-points go to the vehicle only ------------------------------------------------------------


def test_c5_strangers_get_no_setpoints(linked) -> None:
    link, double, port = linked
    link.start_reader()
    strangers = [Stranger(port) for _ in range(MAX_HEARTBEAT_PEERS + 3)]
    gcs_hb = bytes(m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(m.MAVLink(None, 255, 190)))
    # a spoofer: the vehicle's own heartbeat (sysid 3, compid 1), from another address
    spoof = bytes(m.MAVLink_heartbeat_message(2, 12, 1, OFFBOARD, 3, 3).pack(m.MAVLink(None, 3, 1)))
    for _ in range(5):
        for i, s in enumerate(strangers):
            s.send(spoof if i == 0 else gcs_hb)
            s.send(b"\xfd\x09garbage")
        time.sleep(0.05)
    for k in range(20):
        link.send_actuator_controls([0.5] * 4, 1000 * k)
    link.command_long(m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
    for _ in range(3):
        link.send_heartbeat()
    assert _wait(lambda: double.count("SET_ACTUATOR_CONTROL_TARGET") == 20, 2.0)
    time.sleep(0.2)
    got = [s.read() for s in strangers]
    for g in got:
        assert "SET_ACTUATOR_CONTROL_TARGET" not in g and "COMMAND_LONG" not in g, got
    assert sum(1 for g in got if "HEARTBEAT" in g) <= MAX_HEARTBEAT_PEERS, got
    assert double.count("COMMAND_LONG", command=m.MAV_CMD_COMPONENT_ARM_DISARM) == 1 and double.count("HEARTBEAT") >= 3


# -- C9: state from another component, or with a jumping stamp, is rejected --------------------------


def test_c9_odometry_spoof_rejected(linked) -> None:
    link, double, port = linked
    link.start_reader()
    double.streams = {"ODOMETRY": 50.0}
    assert _wait(lambda: link.latest_state is not None, 2.0)
    spoof = Double(port, sysid=3, compid=1)
    spoof.heartbeats = False
    other = Double(port, sysid=3, compid=2)
    other.heartbeats = False
    try:
        for _ in range(20):
            t_now = link.latest_state.t_usec
            spoof.send(spoof.odometry(t_now + 100_000_000))  # 100 s in the future, in the vehicle's name
            other.send(other.odometry(t_now + 20_000))  # plausible, from another component
            time.sleep(0.02)
        time.sleep(0.1)
        st = link.latest_state
        assert abs(st.t - (time.monotonic() - double.t0)) < 0.5  # the double's clock, not the spoofer's
        c = link.rejected_counts()
        assert c.get("state stamp jump", 0) >= 18 and c.get("state from another component", 0) >= 18, c
    finally:
        spoof.close()
        other.close()


# -- C10: the daemon answers before it closes ----------------------------------------------------------


def test_c10_control_server_writes_every_answer_before_close(tmp_path: Path) -> None:
    server = ControlServer(tmp_path / "c.sock")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(str(tmp_path / "c.sock"))
        s.sendall(b"quit\n")
        req = server.requests.get(timeout=5.0)
        req.reply.put({"ok": True})
        server.close()  # returns once the answer is on the socket
        r, _, _ = select.select([s], [], [], 0.0)
        assert r, "close() returned before the answer was written"
        assert s.recv(100).startswith(b'{"ok": true}')


def test_c10_ctl_quit_gets_its_answer(tmp_path: Path) -> None:
    from geopid.sitl.processes import companion_command as _companion_command

    for k in range(3):
        sock = tmp_path / f"d{k}.sock"
        p = subprocess.Popen(
            _companion_command()
            + ["run", "--url", f"udpin://127.0.0.1:{_free_udp_port()}", "--control", str(sock), "--quiet"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            assert _wait(sock.exists, 20.0), p.stderr.read() if p.poll() is not None else "no socket"
            assert ctl(sock, ["quit"], 10.0) == {"ok": True}
            assert p.wait(10.0) == 0
        finally:
            if p.poll() is None:
                p.kill()
                p.wait(5.0)


# -- flights of the real processes ----------------------------------------------------------------------


class Relay:
    """vehicle (14580+i) <-> [bound 14540+i] relay [ephemeral] <-> companion ``udpin`` :attr:`companion_port`.

    ``drop_down(msg, now)``: True drops the vehicle's datagram carrying ``msg``.
    Records the companion's messages (:attr:`up`: wall time, type) and the
    vehicle's heartbeats as forwarded (:attr:`down_hb`: wall time, custom_mode).
    """

    def __init__(self, instance: int, drop_down: Callable[[Any, float], bool] | None = None) -> None:
        self.vside = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vside.bind(("127.0.0.1", 14540 + instance))
        self.cside = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cside.bind(("127.0.0.1", 0))
        self.companion_port = _free_udp_port()
        self.url = f"udpin://127.0.0.1:{self.companion_port}"
        self.vehicle_addr = ("127.0.0.1", 14580 + instance)
        self.drop_down = drop_down or (lambda _msg, _now: False)
        self.up: list[tuple[float, str]] = []
        self.down_hb: list[tuple[float, int]] = []
        self.dropped = 0
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.vside, self.cside], [], [], 0.05)
            for s in r:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                now = time.monotonic()
                msgs = _parse(data)
                try:
                    if s is self.vside:
                        self.vehicle_addr = addr
                        if any(self.drop_down(x, now) for x in msgs):
                            self.dropped += 1
                            continue
                        self.down_hb += [(now, x.custom_mode) for x in msgs if x.get_type() == "HEARTBEAT"]
                        self.cside.sendto(data, ("127.0.0.1", self.companion_port))
                    else:
                        self.up += [(now, x.get_type()) for x in msgs]
                        self.vside.sendto(data, self.vehicle_addr)
                except OSError:
                    pass  # ECONNREFUSED while the companion is not listening yet

    def close(self) -> None:
        self._stop.set()
        self._th.join(2.0)
        self.vside.close()
        self.cside.close()


@pytest.fixture
def relay_factory():
    relays: list[Relay] = []

    def make(instance: int, drop_down: Callable[[Any, float], bool] | None = None) -> Relay:
        r = Relay(instance, drop_down)
        relays.append(r)
        return r

    yield make
    for r in relays:
        r.close()


def _no_traceback(run: Any) -> None:
    err = run.stderr()
    assert "Traceback" not in err and "internal error" not in err, err[-3000:]


@pytest.mark.sitl
@pytest.mark.timeout(200)
def test_c6_flight_survives_lost_heartbeats(sitl_vehicle, sitl_companion, relay_factory) -> None:
    """Real time: the vehicle's HEARTBEATs are all lost for 5 s mid-flight, everything else arrives."""
    v = sitl_vehicle(scenario="hover")
    window: list[float] = []  # [start, end] of the heartbeat outage (monotonic s)

    def drop(msg: Any, now: float) -> bool:
        return msg.get_type() == "HEARTBEAT" and bool(window) and window[0] <= now < window[1]

    relay = relay_factory(v.instance, drop)
    run = sitl_companion(
        relay.url, "fly", "--mode", "attitude", "--scenario", "hover", "--duration", "4", "--stale-timeout", "1.0"
    )
    # the outage starts once the flight does (streams set up): take-off, settle and the mission take > 8 s
    assert _wait(lambda: "flying hover" in run.stderr() or not run.alive, 60.0), run.stderr()[-2000:]
    window += [time.monotonic(), time.monotonic() + 5.0]
    code = run.wait(150)
    _no_traceback(run)
    assert relay.dropped >= 4, relay.dropped  # 4-5 heartbeats in a row were lost
    assert "phase land" in run.stderr()  # and the flight went on past the outage
    assert code == 0, run.stderr()[-3000:]
    rep = run.report()
    assert rep["ok"] and rep["lost"] is None


@pytest.mark.sitl
@pytest.mark.timeout(200)
def test_c12_vehicle_switched_to_hold_ends_the_flight(sitl_vehicle, sitl_companion, relay_factory) -> None:
    """Real time: a ground station switches the vehicle to Hold mid-mission; the companion stops at once."""
    from geopid.lab.link_faults import MavWatch

    v = sitl_vehicle(scenario="hover")
    relay = relay_factory(v.instance)
    hold = px4_modes.encode_custom_mode(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LOITER)  # AUTO.LOITER = Hold
    with MavWatch(v.instance) as watch:
        run = sitl_companion(
            relay.url, "fly", "--mode", "attitude", "--scenario", "hover", "--duration", "20", "--stale-timeout", "1.0"
        )
        assert _wait(lambda: "phase mission" in run.stderr() or not run.alive, 90.0), run.stderr()[-2000:]
        assert run.alive, run.stderr()[-2000:]
        time.sleep(0.5)
        t_switch = time.monotonic()
        watch.command(
            m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LOITER
        )
        code = run.wait(60)
        _no_traceback(run)
        assert code == 1, (code, run.stderr()[-3000:])
        rep = run.report()
        assert not rep["ok"] and rep["left_offboard"] == "AUTO.LOITER", rep.get("error")
        assert "AUTO.LOITER" in rep["error"] and rep["mission_flown_s"] < 19.0
        # Set-points stopped as soon as a heartbeat showing Hold reached the companion.
        t_hold = next(t for t, mode in relay.down_hb if t >= t_switch and mode == hold)
        after = [t for t, kind in relay.up if kind == "SET_ATTITUDE_TARGET" and t > t_hold]
        assert len(after) <= 125, len(after)  # 0.5 s of the 250 Hz stream at most, on a loaded machine
        print(f"\nHold: first Hold heartbeat {t_hold - t_switch:.2f} s after the command, then {len(after)} set-points")
        time.sleep(1.0)
        # and it never took control back: the vehicle stayed out of Offboard
        assert not any(c.mode == "OFFBOARD" for c in watch.changes_since(t_switch + 0.1)), watch.changes


@pytest.mark.sitl
@pytest.mark.timeout(200)
def test_c4_a_flight_on_the_ground_is_not_ok(sitl_vehicle, sitl_companion, tmp_path: Path) -> None:
    """Lockstep: the vehicle is too heavy to lift off; the lifecycle completes, but it never flew."""
    from geopid.lab.link_faults import MavWatch

    src = (Path(__file__).resolve().parents[2] / "mixer" / "airframes" / "quad_x.toml").read_text()
    heavy, light = tmp_path / "heavy.toml", tmp_path / "light.toml"
    # The vehicle weighs 78.5 N; the companion believes 2 kg and never asks for more than about 72 N on
    # the ground (its weight 19.6 N + P 17 N/m x 2.2 m + L_v 14 N s/m x 1 m/s).
    heavy.write_text(src.replace("mass = 4.34", "mass = 8.0"))
    light.write_text(src.replace("mass = 4.34", "mass = 2.0"))
    v = sitl_vehicle(scenario="hover", lockstep=True, extra_args=["--airframe", str(heavy)])
    with MavWatch(v.instance) as watch:
        # no auto-disarm on the ground during the flight (PX4 COM_DISARM_PRFLT)
        watch.send(m.MAVLink_param_set_message(v.instance + 1, 1, b"COM_DISARM_PRFLT", -1.0, m.MAV_PARAM_TYPE_REAL32))
        time.sleep(0.5)
        run = sitl_companion(
            v,
            "fly",
            "--lockstep",
            "--mode",
            "motors",
            "--scenario",
            "hover",
            "--duration",
            "3",
            "--set",
            f'plant.airframe="{light}"',
        )
        code = run.wait(150)
    _no_traceback(run)
    rep = run.report()
    phases = [p["phase"] for p in rep["phases"]]
    assert phases[-2:] == ["disarm", "done"], phases  # the lifecycle itself completed
    assert code == 1 and not rep["ok"], rep
    assert "never left the ground" in rep["error"] or "did not fly the mission" in rep["error"], rep["error"]


def _lockstep_hover(sitl_vehicle, sitl_companion) -> tuple[Any, Any]:
    v = sitl_vehicle(scenario="hover", lockstep=True)
    run = sitl_companion(v, "fly", "--lockstep", "--mode", "motors", "--scenario", "hover", "--duration", "6")
    return v, run


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_c9_spoofed_odometry_changes_nothing_in_lockstep(sitl_vehicle, sitl_companion) -> None:
    """Spoofed ODOMETRY (future stamp in the vehicle's name, or another component's) during a lockstep
    flight: rejected, counted, shown; the flight summary is a clean run's to the last bit."""
    _, clean = _lockstep_hover(sitl_vehicle, sitl_companion)
    assert clean.wait(150) == 0, clean.stderr()[-2000:]
    ref = clean.report()
    v, run = _lockstep_hover(sitl_vehicle, sitl_companion)
    sysid = v.instance + 1
    port = 14540 + v.instance
    spoof = m.MAVLink(None, srcSystem=sysid, srcComponent=1)
    other = m.MAVLink(None, srcSystem=sysid, srcComponent=42)
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        assert _wait(lambda: "phase takeoff" in run.stderr() or not run.alive, 60.0), run.stderr()[-2000:]
        while run.alive:
            for mav, t_usec in ((spoof, 3_600_000_000), (other, 1_000_000)):
                odo = m.MAVLink_odometry_message(
                    t_usec,
                    m.MAV_FRAME_LOCAL_NED,
                    m.MAV_FRAME_LOCAL_NED,
                    5.0,
                    5.0,
                    -9.0,
                    [1.0, 0.0, 0.0, 0.0],
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    NAN21,
                    NAN21,
                )
                s.sendto(bytes(odo.pack(mav)), ("127.0.0.1", port))
                sent += 1
            time.sleep(0.02)
    assert run.wait(150) == 0, run.stderr()[-2000:]
    _no_traceback(run)
    rep = run.report()
    assert sent >= 20
    same = (
        "att_rms_deg",
        "att_max_deg",
        "omega_rms",
        "pos_rms_m",
        "tau_mean",
        "tau_max",
        "mission_samples",
        "phases",
        "refusals",
    )
    assert {k: rep[k] for k in same} == {k: ref[k] for k in same}
    rej = rep["rejected"]
    assert rej.get("state stamp jump", 0) > 0 and rej.get("state from another component", 0) > 0, rej
    assert not ref["rejected"]
    assert "rejected input" in run.stderr()


@pytest.mark.sitl
@pytest.mark.timeout(300)
def test_c13_stale_state_is_not_a_lost_vehicle(
    sitl_vehicle, sitl_companion, relay_factory, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """Real time, daemon: the vehicle's ODOMETRY is lost for 1.5 s mid-mission (all else arrives): the flight
    ends on a stale state, reported as such; the daemon keeps its link and flies again on command."""
    v = sitl_vehicle(scenario="hover")
    cut: list[float] = []

    def drop(msg: Any, now: float) -> bool:
        return msg.get_type() == "ODOMETRY" and bool(cut) and cut[0] <= now < cut[0] + 1.5

    relay = relay_factory(v.instance, drop)
    sock = tmp_path / "c.sock"
    run = sitl_companion(
        relay.url, "run", "--control", str(sock), "--mode", "attitude", "--scenario", "hover", "--stale-timeout", "0.5"
    )
    from geopid.lab.link_faults import MavWatch

    watch = MavWatch(v.instance)
    request.addfinalizer(watch.close)

    def idle() -> bool:
        try:
            return ctl(sock, ["status"], 2.0).get("state") == "idle"
        except SessionError:
            return False

    assert _wait(idle, 30.0), run.stderr()[-2000:]
    assert ctl(sock, ["fly", "--duration", "20"], 10.0).get("ok")
    assert _wait(lambda: "phase mission" in run.stderr() or not run.alive, 90.0), run.stderr()[-2000:]
    cut.append(time.monotonic())
    done = ctl(sock, ["wait", "60"], 70.0)
    s = done["summary"]
    assert not s["ok"] and s["exit_code"] == 3 and s["lost"] == "state", s
    assert "stale state" in s["error"]
    assert _wait(idle, 10.0)
    assert "waiting for the vehicle to come back" not in run.stderr()
    assert "link kept" in run.stderr()
    assert _wait(lambda: watch.armed is False, 40.0)  # the vehicle's own failsafe (Hold, Land) runs its course
    assert ctl(sock, ["fly", "--duration", "2"], 10.0).get("ok")
    again = ctl(sock, ["wait", "120"], 130.0)["summary"]
    assert again["ok"], again
    ctl(sock, ["quit"], 10.0)
    _no_traceback(run)
