"""The vehicle under bad input keeps working and says what it refused (docs/reliability.md, Vehicle: S2, S3,
the stream guard, S5), and its fast paths equal pymavlink's (lockstep speed).

In-process tests run a :class:`SimServer` on real UDP sockets of a reserved SITL
instance and read what it sends on a socket bound where a client listens
(14540+i); the signing test runs ``sim-bridge`` as a process.
"""

from __future__ import annotations

import logging
import math
import random
import socket
import struct
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from geopid.mavlink.signing import Verifier, configure_sender, load_key, parse_key
from mixer.airframe import default_airframe
from sim_bridge.endpoint import REFUSAL_NOTICE_BURST
from sim_bridge.link import Link
from sim_bridge.modes import Result
from sim_bridge.notices import NoticeLimiter
from sim_bridge.params import default_table
from sim_bridge.plant.state import VehicleState
from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.services.streams import INT32_MAX, MAX_LOCKSTEP_TICK_US
from sim_bridge.sim import PlantOptions, Simulation
from tests.helpers.vehicle import SimBridge, reserve_instance

pytestmark = pytest.mark.timeout(120)

AIRFRAME = default_airframe()
ODOMETRY = M.MAVLINK_MSG_ID_ODOMETRY
LPN = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED


class FakeWall:
    """A wall clock the test moves by hand (s)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class Listener:
    """A UDP socket where the vehicle's offboard link sends (14540+i), parsing each datagram on its own."""

    def __init__(self, instance: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 14540 + instance))
        self.sock.settimeout(0.2)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.messages: list[Any] = []

    def read(self, seconds: float = 0.3) -> list[Any]:
        """Everything that arrives within ``seconds`` (also kept in ``messages``)."""
        got: list[Any] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            self.rx.buf, self.rx.buf_index = bytearray(), 0
            got += [m for m in (self.rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.messages += got
        return got

    def close(self) -> None:
        self.sock.close()


def make_server(
    instance: int, lockstep: bool = False, wall: Any = time.monotonic, duration: float | None = None
) -> SimServer:
    sim = Simulation(AIRFRAME, default_table(AIRFRAME, instance + 1), PlantOptions(physics_dt_us=4000))
    return SimServer(sim, ServerConfig(instance=instance, lockstep=lockstep, duration=duration), wall=wall)


@pytest.fixture
def rig() -> Iterator[tuple[SimServer, Listener, FakeWall]]:
    """An in-process real-time vehicle (no loop running) on a fake wall clock, and a client socket."""
    with reserve_instance() as i:
        wall = FakeWall()
        server = make_server(i, wall=wall)
        client = Listener(i)
        try:
            yield server, client, wall
        finally:
            client.close()
            server.close()


def command(server: SimServer, cmd: int, *p: float) -> None:
    params = (list(p) + [0.0] * 7)[:7]
    server.endpoint.handle(M.MAVLink_command_long_message(server.cfg.sysid, 1, cmd, 0, *params), server.links[0])


def acks(msgs: list[Any], cmd: int) -> list[int]:
    return [m.result for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == cmd]


def texts(msgs: list[Any]) -> list[str]:
    """STATUSTEXTs, chunks (same non-zero ``id``) joined."""
    out: list[str] = []
    last_id = 0
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id and m.id == last_id:
            out[-1] += m.text
        else:
            out.append(m.text)
        last_id = m.id
    return out


# -- S2: a reply that does not fit; a handler that raises -------------------------------------------


def test_set_message_interval_refuses_what_does_not_fit_and_get_always_answers(rig) -> None:
    server, client, _wall = rig
    SET, GET = M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL
    before = server.schedulers[0].interval_us(LPN)
    for bad in (1e12, INT32_MAX + 1.0, math.inf, math.nan):
        command(server, SET, LPN, bad)
        got = client.read()
        assert acks(got, SET) == [Result.DENIED], (bad, got)
        assert any("SET_MESSAGE_INTERVAL denied" in t for t in texts(got)), (bad, texts(got))
        assert server.schedulers[0].interval_us(LPN) == before
        command(server, GET, LPN)  # S2: this got no COMMAND_ACK at all after 1e12 had been accepted
        got = client.read()
        assert acks(got, GET) == [Result.ACCEPTED]
        assert [m.interval_us for m in got if m.get_type() == "MESSAGE_INTERVAL"] == [before]
    command(server, SET, LPN, float(INT32_MAX))  # the largest interval MESSAGE_INTERVAL can report: fine
    command(server, GET, LPN)
    got = client.read()
    assert acks(got, SET) == [Result.ACCEPTED] and acks(got, GET) == [Result.ACCEPTED]
    assert [m.interval_us for m in got if m.get_type() == "MESSAGE_INTERVAL"] == [INT32_MAX]
    assert server.endpoint.counters.handler_errors == 0


def test_lockstep_tick_longer_than_the_limit_is_denied() -> None:
    with reserve_instance() as i:
        server = make_server(i, lockstep=True)
        client = Listener(i)
        try:
            assert server.lockstep is not None
            tick = server.lockstep.tick_us
            command(server, M.MAV_CMD_SET_MESSAGE_INTERVAL, ODOMETRY, MAX_LOCKSTEP_TICK_US + 4000.0)
            got = client.read()
            assert acks(got, M.MAV_CMD_SET_MESSAGE_INTERVAL) == [Result.DENIED]
            assert server.lockstep.tick_us == tick
            command(server, M.MAV_CMD_SET_MESSAGE_INTERVAL, ODOMETRY, 8000.0)
            assert acks(client.read(), M.MAV_CMD_SET_MESSAGE_INTERVAL) == [Result.ACCEPTED]
            assert server.lockstep.tick_us == 8000
        finally:
            client.close()
            server.close()


def force_position(sim: Simulation, north_m: float) -> None:
    """Put the vehicle ``north_m`` north: 1e39 m is finite but no float32 holds it (ODOMETRY, LOCAL_POSITION_NED)."""
    s = sim.state
    sim.state = VehicleState(s.t, np.array((north_m, 0.0, 0.0)), s.velocity, s.R, s.omega, s.motors)


def test_a_command_whose_handler_raises_gets_failed_and_the_vehicle_goes_on(rig, caplog) -> None:
    server, client, wall = rig
    REQ = M.MAV_CMD_REQUEST_MESSAGE
    force_position(server.sim, 1e39)
    caplog.set_level(logging.ERROR, logger="sim_bridge.endpoint")
    for _ in range(3):  # REQUEST_MESSAGE builds the reply inside the handler: it raises OverflowError
        command(server, REQ, LPN)
    got = client.read()
    assert acks(got, REQ) == [Result.FAILED] * 3
    assert sum("Command 512 failed" in t for t in texts(got)) == 3
    assert server.endpoint.counters.handler_errors == 3
    assert server.error_counts()[4] >= 3  # SYS_STATUS errors_count4
    logged = [r for r in caplog.records if "handling command 512" in r.getMessage()]
    assert len(logged) == 1 and logged[0].exc_info is not None  # once, with the traceback
    wall.now += 11.0  # after the log period: one line with the count, no traceback
    command(server, REQ, LPN)
    logged = [r for r in caplog.records if "handling command 512" in r.getMessage()]
    assert len(logged) == 2 and "4 handler errors so far" in logged[1].getMessage() and not logged[1].exc_info
    # the vehicle still answers
    command(server, REQ, M.MAVLINK_MSG_ID_ATTITUDE)
    got = client.read()
    assert acks(got, REQ)[-1] == Result.ACCEPTED and any(m.get_type() == "ATTITUDE" for m in got)


# -- S3: refusals share one rate limit -----------------------------------------------------------------


def test_notice_limiter_burst_window_and_count() -> None:
    lim = NoticeLimiter(1.0, burst=2)
    assert [lim.annotate(f"t{k}", 0.0) for k in range(5)] == ["t0", "t1", None, None, None]
    assert lim.annotate("late", 0.99) is None
    assert lim.annotate("next", 1.0) == "next (+4 suppressed)"
    assert lim.annotate("again", 1.2) == "again" and lim.suppressed_total == 4
    with pytest.raises(ValueError):
        NoticeLimiter(0.0)
    with pytest.raises(ValueError):
        NoticeLimiter(1.0, burst=0)


def test_refused_commands_and_unknown_params_are_rate_limited_together(rig) -> None:
    server, client, wall = rig
    ep, link = server.endpoint, server.links[0]
    sysid = server.cfg.sysid
    for k in range(40):
        ep.handle(M.MAVLink_param_set_message(sysid, 1, f"NO_PARAM_{k}".encode(), 1.0, 9), link)
    # a refused mode switch (no set-point stream) in the same second: refused, ACK'ed, its text held back
    command(server, M.MAV_CMD_DO_SET_MODE, 1, 6)
    ep.flush_notices()
    got = client.read()
    assert acks(got, M.MAV_CMD_DO_SET_MODE) == [Result.TEMPORARILY_REJECTED]
    said = texts(got)
    assert said == [f"[pm] unknown param: NO_PARAM_{k}" for k in range(REFUSAL_NOTICE_BURST)]
    assert ep.counters.params_unknown == 40 and ep.counters.statustexts_suppressed == 41 - REFUSAL_NOTICE_BURST
    wall.now += 1.0
    ep.handle(M.MAVLink_param_set_message(sysid, 1, b"NO_PARAM_X", 1.0, 9), link)
    assert texts(client.read()) == [f"[pm] unknown param: NO_PARAM_X (+{41 - REFUSAL_NOTICE_BURST} suppressed)"]
    command(server, M.MAV_CMD_DO_SET_MODE, 1, 6)
    ep.flush_notices()
    assert texts(client.read()) == ["Switching to Offboard is currently not possible: no offboard setpoints"]
    assert server.error_counts()[4] == 41 + 2  # every refusal counted, said or not


# -- stream guard ----------------------------------------------------------------------------------


def test_a_stream_that_cannot_be_packed_is_reported_once_and_the_rest_flows() -> None:
    with reserve_instance() as i:
        server = make_server(i, duration=1.5)
        client = Listener(i)
        force_position(server.sim, 1e39)  # the plant keeps it there (disarmed, on no ground contact in x)
        error: list[BaseException] = []

        def serve() -> None:
            try:
                server.run()
            except BaseException as exc:
                error.append(exc)

        t = threading.Thread(target=serve, daemon=True)
        try:
            t.start()
            while t.is_alive():
                client.read(0.2)
            t.join(5.0)
            client.read(0.3)
        finally:
            client.close()
            server.close()
        assert not t.is_alive() and not error, error
        kinds = Counter(m.get_type() for m in client.messages)
        assert kinds["ODOMETRY"] == 0 and kinds["LOCAL_POSITION_NED"] == 0
        assert kinds["HEARTBEAT"] >= 1 and kinds["ATTITUDE"] >= 50 and kinds["SYS_STATUS"] >= 2, kinds
        assert kinds["HIGHRES_IMU"] >= 20 and kinds["ACTUATOR_OUTPUT_STATUS"] >= 5, kinds
        said = [t for t in texts(client.messages) if t.startswith("Telemetry:")]
        assert sorted(said) == [
            "Telemetry: LOCAL_POSITION_NED not sent (OverflowError)",
            "Telemetry: ODOMETRY not sent (OverflowError)",
        ], said
        by_id = server.stream_errors_by_id
        assert set(by_id) == {ODOMETRY, LPN} and by_id[ODOMETRY] >= 10 and by_id[LPN] >= 10
        assert server.stream_errors == sum(by_id.values())
        assert server.sim.t >= 1.5  # ran to its end


# -- S5: streams only for who has the key ---------------------------------------------------------------


def test_with_signing_an_unsigned_set_message_interval_is_ignored(tmp_path: Path) -> None:
    key_path = tmp_path / "key"
    key_path.write_text("5a" * 32 + "\n")
    key_path.chmod(0o600)
    key = load_key(key_path)
    with reserve_instance() as i, SimBridge("--instance", str(i), "--signing-key", str(key_path)):
        client = Listener(i)
        dst = ("127.0.0.1", 14580 + i)
        signed = M.MAVLink(None, i + 1, 191)
        configure_sender(signed, key, 2)
        unsigned = M.MAVLink(None, i + 1, 191)
        verifier = Verifier(key)

        def set_interval(mav: M.MAVLink, interval: float) -> None:
            msg = M.MAVLink_command_long_message(
                i + 1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ODOMETRY, interval, 0, 0, 0, 0, 0
            )
            client.sock.sendto(bytes(msg.pack(mav)), dst)

        try:
            client.read(1.0)  # the vehicle learns nobody yet: it sends to 14540+i by default
            assert any(m.get_type() == "ODOMETRY" for m in client.read(0.5))
            set_interval(unsigned, -1.0)  # stop ODOMETRY, unsigned
            got = client.read(1.5)
            assert not acks(got, M.MAV_CMD_SET_MESSAGE_INTERVAL)
            assert sum(m.get_type() == "ODOMETRY" for m in got[len(got) // 2 :]) >= 5  # still streaming
            assert any(t.startswith("Signing: 1 rejected (1 unsigned") for t in texts(got)), texts(got)
            set_interval(signed, -1.0)  # the same, signed with the key: obeyed
            got = client.read(0.5)
            assert acks(got, M.MAV_CMD_SET_MESSAGE_INTERVAL) == [Result.ACCEPTED]
            assert not any(m.get_type() == "ODOMETRY" for m in client.read(0.5))
            assert all(verifier.check(m.get_msgbuf()).ok for m in client.messages)  # all it sent was signed
        finally:
            client.close()


# -- fast paths: the same as pymavlink's -------------------------------------------------------------


def _random_messages(rng: random.Random) -> list[Any]:
    f = lambda: rng.choice((0.0, 1.0, -1.5, 0.25, rng.uniform(-1e3, 1e3), math.nan, math.inf, 3.0e38))  # noqa: E731
    b = lambda: rng.randrange(256)  # noqa: E731
    return [
        M.MAVLink_set_actuator_control_target_message(rng.randrange(2**64), b(), b(), b(), [f() for _ in range(8)]),
        M.MAVLink_set_attitude_target_message(
            rng.randrange(2**32), b(), b(), b(), [f() for _ in range(4)], f(), f(), f(), f()
        ),
        M.MAVLink_hil_actuator_controls_message(
            rng.randrange(2**64), [f() for _ in range(16)], b(), rng.randrange(2**64)
        ),
        M.MAVLink_heartbeat_message(b(), b(), b(), rng.randrange(2**32), b(), 3),
        M.MAVLink_set_position_target_local_ned_message(
            rng.randrange(2**32), b(), b(), b(), rng.randrange(2**16), *[f() for _ in range(11)]
        ),
    ]


def _fields(m: Any) -> list[Any]:
    out = []
    for name in m.get_fieldnames():
        v = getattr(m, name)
        out.append(
            [struct.pack("<d", x) for x in v]
            if isinstance(v, list)
            else struct.pack("<d", v)
            if isinstance(v, float)
            else v
        )
    return out


def test_fast_decode_equals_pymavlink_and_leaves_bad_frames_to_it() -> None:
    rng = random.Random(7)
    link = Link("test", ("127.0.0.1", 0), ("127.0.0.1", 9), 1, 1)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    key = parse_key(b"11" * 32)
    try:
        frames: list[bytes] = []
        for k in range(60):
            mav = M.MAVLink(None, rng.randrange(1, 255), rng.randrange(256))
            if k % 3 == 0:
                configure_sender(mav, key, 1)  # signed: same fields, the raw frame kept for the Verifier
            frames += [bytes(m.pack(mav)) for m in _random_messages(rng)]
        bad = bytearray(frames[0])
        bad[12] ^= 0x40  # a payload byte: the CRC no longer matches
        trailing = frames[1] + b"\x00"  # not exactly one frame: pymavlink's path
        got: list[Any] = []
        sent = frames + [bytes(bad), trailing]
        for k in range(0, len(sent), 20):  # a few at a time: the receive buffer must not overflow
            for data in sent[k : k + 20]:
                sender.sendto(data, link.local)
            want = sum(1 for d in sent[: k + 20] if d != bytes(bad))
            deadline = time.monotonic() + 5.0
            while len(got) < want and time.monotonic() < deadline:
                got += link.receive()
                time.sleep(0.005)
        assert len(got) == len(frames) + 1  # every good frame, the trailing one too; the corrupt one dropped
        assert link.counters.rx_malformed >= 1
        ref = M.MAVLink(None)
        ref.robust_parsing = True
        for data, m in zip(frames + [frames[1]], got):
            (r,) = ref.parse_buffer(data)
            assert m.get_type() == r.get_type() and _fields(m) == _fields(r)
            assert bytes(m.get_msgbuf()) == bytes(r.get_msgbuf()) and m.get_crc() == r.get_crc()
            assert vars(m.get_header()) == vars(r.get_header())
            assert (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) == (
                r.get_srcSystem(),
                r.get_srcComponent(),
                r.get_seq(),
            )
    finally:
        sender.close()
        link.close()


# -- S6: set-points N ticks late, in lockstep -------------------------------------------------------


def test_lockstep_setpoints_take_effect_sim_ls_delay_ticks_late() -> None:
    from sim_bridge.modes import Mode
    from sim_bridge.setpoints import MotorSetpoint

    delay = 3
    with reserve_instance() as i:
        server = make_server(i, lockstep=True)
        try:
            sim, ep, link = server.sim, server.endpoint, server.links[0]
            sim.params.set("SIM_LS_DELAY", delay)
            server.lockstep.published(sim.t_us, server.wall())  # as run() does at the start
            sent: list[float] = []

            def tick() -> None:  # answer the current tick with a set-point of its own value
                u = 0.2 + 0.001 * len(sent)
                sent.append(u)
                ep.handle(
                    M.MAVLink_set_actuator_control_target_message(sim.t_us, 0, i + 1, 1, [u] * 4 + [0.0] * 4), link
                )

            for _ in range(20):
                tick()
            assert sim.vehicle.counters.setpoints_accepted == 20 - delay  # the last `delay` still wait
            command(server, M.MAV_CMD_DO_SET_MODE, 1, 6)
            command(server, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert sim.vehicle.mode is Mode.OFFBOARD and sim.vehicle.armed
            for _ in range(30):
                tick()
                sp = sim.vehicle.control_setpoint()
                assert isinstance(sp, MotorSetpoint)
                # what flies from this tick on answered the tick `delay` ticks ago
                assert float(sp.commands[0]) == pytest.approx(sent[-1 - delay], abs=1e-6)
            assert server.lockstep.ticks == 50 and sim.t_us == 50 * 4000
            sim.params.set("SIM_LS_DELAY", 0)  # back to none: what waited goes first, in order
            tick()
            assert float(sim.vehicle.control_setpoint().commands[0]) == pytest.approx(sent[-1], abs=1e-6)
            assert sim.vehicle.counters.setpoints_accepted == len(sent)
        finally:
            server.close()


def test_rejected_input_is_logged_at_a_bounded_rate_and_summed_up_at_exit() -> None:
    """Garbage and set-points for another system, sent for about 3 s: the vehicle's stderr
    says what it rejected at most once a second (with what was added), and its totals when
    it stops; nothing is printed for a clean run."""
    with reserve_instance() as i:
        with SimBridge("--instance", str(i)) as clean:
            time.sleep(1.5)
        assert clean.returncode == 0
        assert "rejected input" not in clean.stderr

        with SimBridge("--instance", str(i)) as v:
            tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
            rng = random.Random(3)
            t0 = time.monotonic()
            sent = 0
            while time.monotonic() - t0 < 3.0:
                tx.sendto(bytes(rng.randrange(256) for _ in range(40)), ("127.0.0.1", 14580 + i))
                foreign = M.MAVLink_set_attitude_target_message(0, 1 if i != 0 else 2, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
                tx.sendto(foreign.pack(mav), ("127.0.0.1", 14580 + i))
                sent += 1
                time.sleep(0.005)
            tx.close()
            time.sleep(1.2)
        assert v.returncode == 0
        err = v.stderr
    lines = [ln for ln in err.splitlines() if "rejected input in the last" in ln]
    assert 2 <= len(lines) <= 6, err[-3000:]  # ~4 s of wall time, at most one line a second
    assert all("for another system" in ln for ln in lines[:2]), lines
    added = sum(int(ln.split("+")[-1].split()[0]) for ln in lines if "for another system" in ln.split(",")[-1])
    summary = [ln for ln in err.splitlines() if "rejected input over the run" in ln]
    assert len(summary) == 1, err[-3000:]
    total_foreign = int(summary[0].split(" for another system")[0].split()[-1])
    assert total_foreign == sent  # every foreign set-point counted, none lost
    assert added <= total_foreign
    assert "dropped frames (malformed or unsigned)" in summary[0]
    assert "Traceback" not in err
