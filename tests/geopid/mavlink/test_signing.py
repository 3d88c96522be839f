"""MAVLink 2 signing (``--signing-key``): the key file, the gate, the vehicle, the companion, a signed flight.

What each test shows:

* key files: the hex format and PX4's 40-byte ``mavlink-signing-key.bin`` load;
  a wrong file is refused with a message naming the file and both formats; a
  passphrase gives SHA-256(passphrase) as MAVProxy's ``signing setup``;
* :class:`geopid.mavlink.signing.Verifier`: signed frames pass once; unsigned, wrongly signed,
  tampered and replayed frames (same frame again, older timestamp, a new stream
  older than a minute) are refused and counted; a forged frame with a far-future
  timestamp does not lock the genuine sender out (pymavlink's gate would); a sender
  whose timestamp follows the wall clock stays acceptable to a receiver that restarts;
* the vehicle (a real ``sim-bridge`` process): a signed command is ACKed and every
  frame it sends is signed; an unsigned, a wrongly signed and a replayed command
  get no ACK, count in SYS_STATUS ``errors_comm`` (1, 2, 3) and are reported by
  STATUSTEXT; the captured frame sent to the other (GCS) link is a replay too (4);
  the unsigned sender does not become the link's peer;
* the companion: it drops unsigned and replayed vehicle frames (state, ACKs and
  texts untouched) and sends only to a verified sender; against a vehicle without
  the key it stops with a message that says why;
* a signed lockstep hover in motors mode flies (exit 0, rejections 0 on both sides);
* ``sim-bridge --bind 0.0.0.0`` without a key warns; with a key, or on loopback, it does not.
"""

from __future__ import annotations

import hashlib
import os
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from geopid.mavlink import px4_modes
from geopid.mavlink import signing as mavsign
from geopid.mavlink.signing import KeyFileError, Verdict, Verifier, configure_sender, load_key, parse_key
from tests.helpers.vehicle import REPO, SimBridge, command, env, reserve_instance

pytestmark = pytest.mark.timeout(180)

NOW = 1.75e9  # a fixed Unix time for the unit tests (2025)


def _key_file(tmp_path: Path, name: str = "key", passphrase: str | None = None) -> Path:
    path = tmp_path / name
    cmd = [sys.executable, "-m", "geopid.mavlink.signing", "keygen", str(path)]
    if passphrase is not None:
        cmd += ["--passphrase", passphrase]
    r = subprocess.run(cmd, cwd=REPO, env=env(), capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    return path


def _sender(
    key: mavsign.SigningKey, link_id: int = 0, sysid: int = 1, compid: int = 191, wall: float = NOW
) -> M.MAVLink:
    mav = M.MAVLink(None, sysid, compid)
    configure_sender(mav, key, link_id, wall=wall)
    return mav


def _frame(mav: M.MAVLink, msg: M.MAVLink_message | None = None) -> bytes:
    msg = msg or M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(mav))


# -- key files ---------------------------------------------------------------------------------


def test_key_file_formats_and_passphrase(tmp_path: Path) -> None:
    path = _key_file(tmp_path, passphrase="correct horse")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600  # written private
    key = load_key(path)
    assert key.secret == hashlib.sha256(b"correct horse").digest()  # MAVProxy's passphrase_to_key
    assert key.warnings == () and "correct" not in repr(key)  # repr never shows the key
    # the same key as plain hex with comments, upper case, CRLF
    hexfile = tmp_path / "hex"
    hexfile.write_bytes(b"# a comment\r\n\r\n  " + key.secret.hex().upper().encode() + b"  \r\n")
    assert load_key(hexfile).secret == key.secret
    assert load_key(hexfile).warnings  # 0644: readable by others, said so
    # PX4's key file: 32-byte key + uint64 LE timestamp; the timestamp bounds ours
    px4 = tmp_path / "mavlink-signing-key.bin"
    px4.write_bytes(key.secret + (123_456_789).to_bytes(8, "little"))
    k4 = load_key(px4)
    assert k4.secret == key.secret and k4.timestamp == 123_456_789
    mav = M.MAVLink(None)
    configure_sender(mav, k4, 0, wall=mavsign.keys.EPOCH_2015)  # a clock at 2015: PX4's timestamp wins
    assert mav.signing.timestamp == 123_456_790
    # keygen never overwrites
    r = subprocess.run(
        [sys.executable, "-m", "geopid.mavlink.signing", "keygen", str(path)],
        cwd=REPO,
        env=env(),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "not overwritten" in r.stderr
    assert load_key(path).secret == key.secret


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"", "no key line"),
        (b"00112233", "8 characters"),
        (b"zz" * 32, "'z' is not a hex digit"),
        (b"ab" * 32 + b"\n" + b"cd" * 32, "2 non-comment lines"),
        (bytes(range(32)), "expected 64 hexadecimal digits"),  # 32 raw bytes: not one of the formats
        (b"00" * 32, "all-zero key"),
        (bytes(40), "all-zero key"),
    ],
)
def test_wrong_key_file_names_the_file_and_the_format(tmp_path: Path, content: bytes, why: str) -> None:
    path = tmp_path / "badkey"
    path.write_bytes(content)
    with pytest.raises(KeyFileError) as ei:
        load_key(path)
    msg = str(ei.value)
    assert msg.startswith(str(path)) and why in msg
    if "all-zero" not in why:
        assert "64 hexadecimal digits" in msg and "mavlink-signing-key.bin" in msg
    with pytest.raises(KeyFileError, match="cannot read the key file"):
        load_key(tmp_path / "missing")
    with pytest.raises(KeyFileError, match="is a directory"):
        load_key(tmp_path)


# -- the gate ----------------------------------------------------------------------------------


def test_verifier_accepts_once_and_refuses_the_rest() -> None:
    key = parse_key(b"11" * 32)
    other = parse_key(b"22" * 32)
    wall = [NOW]
    v = Verifier(key, wall=lambda: wall[0])
    mav = _sender(key)
    f1, f2 = _frame(mav), _frame(mav)
    assert v.check(f1) is Verdict.ACCEPTED
    assert v.check(f1) is Verdict.REPLAYED  # the same captured frame again
    assert v.check(f2) is Verdict.ACCEPTED  # the next one (timestamp + 1)
    assert v.check(f1) is Verdict.REPLAYED  # an older one of the same stream
    # unsigned: refused, except RADIO_STATUS (a SiK radio injects it unsigned)
    plain = M.MAVLink(None, 1, 191)
    assert v.check(_frame(plain)) is Verdict.UNSIGNED
    radio = M.MAVLink_radio_status_message(200, 190, 90, 80, 10, 0, 0)
    assert v.check(_frame(plain, radio)) is Verdict.UNSIGNED_ALLOWED
    # another key; a tampered payload with a good CRC (the signature covers the CRC)
    assert v.check(_frame(_sender(other))) is Verdict.BAD_SIGNATURE
    good = bytearray(_frame(mav))
    good[14] ^= 0x01
    assert v.check(bytes(good)) is Verdict.BAD_SIGNATURE
    # a new stream (link id 5) that is more than a minute old: stale; within the minute: fine
    assert v.check(_frame(_sender(key, link_id=5, wall=NOW - 61.0))) is Verdict.STALE
    assert v.check(_frame(_sender(key, link_id=6, wall=NOW - 59.0))) is Verdict.ACCEPTED
    c = v.counters
    assert (c.accepted, c.unsigned_allowed, c.unsigned, c.bad_signature, c.replayed) == (3, 1, 1, 2, 3)
    assert c.rejected == 6 and c.describe() == "6 rejected (1 unsigned, 2 bad signature, 3 replayed)"


def test_a_long_running_sender_keeps_its_timestamp_on_the_wall_clock() -> None:
    """pymavlink adds 1 per packet only: a sender started 10 min ago that sent little is 10 min behind,
    and a receiver that (re)starts now takes its stream for a stale replay. refresh_timestamp fixes that."""
    key = parse_key(b"55" * 32)
    restarted = Verifier(key, wall=lambda: NOW + 600.0)
    mav = _sender(key, link_id=1)  # set up at NOW
    assert restarted.check(_frame(mav)) is Verdict.STALE
    mavsign.refresh_timestamp(mav, wall=NOW + 600.0)
    assert restarted.check(_frame(mav)) is Verdict.ACCEPTED


def test_a_forged_future_timestamp_does_not_lock_out_the_sender() -> None:
    """pymavlink's check_signature stores a stream's timestamp before comparing the signature;
    ours stores it only for a frame whose signature checked out."""
    key = parse_key(b"33" * 32)
    v = Verifier(key, wall=lambda: NOW)
    forged = bytearray(_frame(_sender(key)))
    future = mavsign.timestamp_now(NOW + 3600.0)
    forged[-12:-6] = future.to_bytes(6, "little")  # same stream, an hour ahead, signature now wrong
    assert v.check(bytes(forged)) is Verdict.BAD_SIGNATURE
    assert v.check(_frame(_sender(key, wall=NOW + 1.0))) is Verdict.ACCEPTED


# -- the vehicle -------------------------------------------------------------------------------


class Client:
    """A raw UDP MAVLink client on the vehicle's offboard link (14540+i), signing with ``key``."""

    def __init__(self, instance: int, key: mavsign.SigningKey, port: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 14540 + instance if port is None else port))
        self.dst = ("127.0.0.1", 14580 + instance)
        self.sysid = instance + 1
        self.mav = M.MAVLink(None, self.sysid, 191)
        configure_sender(self.mav, key, 2)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.verifier = Verifier(key)
        self.messages: list[tuple[M.MAVLink_message, Verdict]] = []

    def command(self, command: int, p1: float = 0.0, mav: M.MAVLink | None = None) -> bytes:
        """Pack (signed by us unless ``mav`` is given) and send one COMMAND_LONG; returns the frame."""
        frame = bytes(
            M.MAVLink_command_long_message(self.sysid, 1, command, 0, p1, 0, 0, 0, 0, 0, 0).pack(mav or self.mav)
        )
        self.sock.sendto(frame, self.dst)
        return frame

    def wait(self, mtype: str, cond=lambda m: True, timeout: float = 20.0) -> M.MAVLink_message:
        """Read (and keep) everything until ``mtype`` with ``cond`` arrives; AssertionError after ``timeout``."""
        deadline = time.monotonic() + timeout
        self.sock.settimeout(0.2)
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.messages.append((m, self.verifier.check(m.get_msgbuf())))
                if m.get_type() == mtype and cond(m):
                    return m
        raise AssertionError(f"no {mtype} within {timeout:g} s")

    def acks(self, command: int) -> int:
        return sum(1 for m, _ in self.messages if m.get_type() == "COMMAND_ACK" and m.command == command)

    def probe(self) -> M.MAVLink_message:
        """A signed SYS_STATUS request; everything sent before it has been handled when its ACK comes."""
        self.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS)
        return self.wait("SYS_STATUS")

    def close(self) -> None:
        self.sock.close()


def test_vehicle_ignores_unsigned_wrongly_signed_and_replayed_commands(tmp_path: Path) -> None:
    key = load_key(_key_file(tmp_path))
    other = load_key(_key_file(tmp_path, "other"))
    with (
        reserve_instance() as i,
        SimBridge("--instance", str(i), "--lockstep", "--signing-key", str(tmp_path / "key")) as sb,
    ):
        assert f"signing on (key {key.fingerprint})" in sb.banner
        c = Client(i, key)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        attacker.bind(("127.0.0.1", 0))
        attacker.setblocking(False)
        try:
            req = M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # answered by AUTOPILOT_VERSION + ACK
            captured = c.command(req)
            c.wait("COMMAND_ACK", lambda m: m.command == req)
            assert c.probe().errors_comm == 0
            # 1. unsigned, from another address: no ACK, counted, and that address is not the peer
            attacker.sendto(
                bytes(
                    M.MAVLink_command_long_message(i + 1, 1, req, 0, 0, 0, 0, 0, 0, 0, 0).pack(
                        M.MAVLink(None, i + 1, 191)
                    )
                ),
                c.dst,
            )
            text = c.wait("STATUSTEXT", lambda m: m.text.startswith("Signing: 1 rejected"))
            assert "(1 unsigned" in text.text
            assert c.probe().errors_comm == 1
            with pytest.raises(BlockingIOError):
                attacker.recv(65535)  # the STATUSTEXT and the replies went to the client, not here
            # 2. signed with another key
            bad = M.MAVLink(None, i + 1, 191)
            configure_sender(bad, other, 2)
            c.command(req, mav=bad)
            assert c.probe().errors_comm == 2
            # 3. the captured signed frame, resent as it was; 4. the same to the GCS link (one replay window)
            c.sock.sendto(captured, c.dst)
            assert c.probe().errors_comm == 3
            c.sock.sendto(captured, ("127.0.0.1", 18570 + i))
            c.probe()  # the vehicle reads the offboard link first in a loop turn: the second probe is after it
            assert c.probe().errors_comm == 4
            assert c.acks(req) == 1  # only the genuine command was answered
            c.wait("STATUSTEXT", lambda m: m.text.startswith("Signing: 4 rejected"))  # (at most 1/s)
            # every frame the vehicle sent was signed with the key, none refused by our gate
            verdicts = {v for _, v in c.messages}
            assert verdicts == {Verdict.ACCEPTED}, verdicts
        finally:
            c.close()
            attacker.close()
    assert sb.returncode == 0
    assert "Signing: 4 rejected (1 unsigned, 1 bad signature, 2 replayed); last: replayed COMMAND_LONG" in sb.stderr


# -- the companion -----------------------------------------------------------------------------


def test_companion_link_drops_what_the_vehicle_did_not_sign(tmp_path: Path) -> None:
    from companion.link import MavLink

    key = parse_key(b"44" * 32)
    with reserve_instance() as i:
        link = MavLink(f"udpin://127.0.0.1:{14540 + i}", signing=key).open()
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vehicle.bind(("127.0.0.1", 14580 + i))
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger.bind(("127.0.0.1", 0))
        try:
            for s in (vehicle, stranger):
                s.settimeout(2.0)
            dst = ("127.0.0.1", 14540 + i)
            vmav = _sender(key, sysid=i + 1, compid=1, wall=time.time())
            hb = M.MAVLink_heartbeat_message(2, 12, 129, px4_modes.encode_custom_mode(px4_modes.MAIN_OFFBOARD), 4, 3)
            # a stranger speaks first (unsigned): not the vehicle, not a destination
            stranger.sendto(_frame(M.MAVLink(None, i + 1, 1), hb), dst)
            deadline = time.monotonic() + 10
            while link.signing_counters.unsigned == 0 and time.monotonic() < deadline:
                link.pump(timeout=0.05)
            assert link.vehicle is None and link.signing_counters.unsigned == 1
            # the signed vehicle heartbeat: accepted, and now we send to it
            signed_hb = _frame(vmav, hb)
            vehicle.sendto(signed_hb, dst)
            while link.vehicle is None and time.monotonic() < deadline:
                link.pump(timeout=0.05)
            assert link.vehicle is not None and link.vehicle.sysid == i + 1
            link.send_heartbeat()
            data = vehicle.recv(65535)
            assert mavsign.frame_info(data).signed  # what we send is signed
            assert Verifier(key).check(data) is Verdict.ACCEPTED
            with pytest.raises(BlockingIOError):
                stranger.setblocking(False)
                stranger.recv(65535)  # the unsigned stranger got nothing
            # replayed and unsigned texts never reach the flight logic
            vehicle.sendto(signed_hb, dst)  # replay
            vehicle.sendto(_frame(M.MAVLink(None, i + 1, 1), M.MAVLink_statustext_message(2, b"unsigned text")), dst)
            vehicle.sendto(_frame(vmav, M.MAVLink_statustext_message(6, b"signed text")), dst)
            texts: list[str] = []
            while not texts and time.monotonic() < deadline:
                link.pump(timeout=0.05)
                texts += [e.text for e in link.drain_events() if e.kind == "text"]
            assert texts == ["signed text"]
            c = link.signing_counters
            assert (c.accepted, c.unsigned, c.replayed, c.bad_signature) == (2, 2, 1, 0)
        finally:
            link.close()
            vehicle.close()
            stranger.close()


@pytest.mark.sitl
@pytest.mark.parametrize("vehicle_key", [None, "other"])
def test_companion_refuses_a_vehicle_without_the_key(
    sitl_vehicle, sitl_companion, tmp_path: Path, vehicle_key: str | None
) -> None:
    ours = _key_file(tmp_path, "ours")
    extra = () if vehicle_key is None else ("--signing-key", str(_key_file(tmp_path, vehicle_key)))
    vehicle = sitl_vehicle(scenario="hover", lockstep=True, extra_args=extra)
    run = sitl_companion(
        vehicle,
        "fly",
        "--lockstep",
        "--scenario",
        "hover",
        "--duration",
        "2",
        "--connect-timeout",
        "2",
        "--signing-key",
        str(ours),
    )
    assert run.wait(60) == 3
    err = run.stderr()
    assert "Traceback" not in err and "no vehicle heartbeat" in err
    kind = "unsigned" if vehicle_key is None else "bad signature"
    assert "is the vehicle using the same --signing-key" in err and "rejected" in err and kind in err


@pytest.mark.sitl
def test_signed_lockstep_hover_in_motors_mode(sitl_vehicle, sitl_companion, tmp_path: Path) -> None:
    key = _key_file(tmp_path)
    os.chmod(key, 0o600)
    vehicle = sitl_vehicle(scenario="hover", lockstep=True, extra_args=("--signing-key", str(key)))
    run = sitl_companion(
        vehicle,
        "fly",
        "--lockstep",
        "--scenario",
        "hover",
        "--set",
        "initial.offset=[0.0, 0.0, 0.0]",
        "--mode",
        "motors",
        "--duration",
        "3",
        "--signing-key",
        str(key),
        "--quiet",
    )
    code = run.wait(120)
    assert code == 0, run.stderr()[-3000:]
    rep = run.report()
    assert rep["ok"] and rep["mission_flown_s"] == pytest.approx(3.0)
    assert rep["pos_rms_m"] < 0.01  # measured 1.9 mm
    s = rep["signing"]
    assert s["rejected"] == 0 and s["accepted"] > 1000  # every vehicle frame signed and accepted
    vehicle.stop()
    log = vehicle.log_path.read_text()
    assert "signing on" in log and "Signing:" not in log  # the vehicle refused nothing of ours


# -- the bind warning --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("bind", "signed", "warns"), [("0.0.0.0", False, True), ("0.0.0.0", True, False), ("127.0.0.1", False, False)]
)
def test_bind_beyond_loopback_without_signing_warns(tmp_path: Path, bind: str, signed: bool, warns: bool) -> None:
    args = ["--bind", bind, "--duration", "0.05"]
    if signed:
        args += ["--signing-key", str(_key_file(tmp_path))]
    with reserve_instance() as i:
        cmd = [*command(), "--instance", str(i), *args]
        r = subprocess.run(cmd, cwd=REPO, env=env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    warned = "without --signing-key" in r.stderr
    assert warned == warns, r.stderr
    if warns:
        assert f"--bind {bind}" in r.stderr and "Traceback" not in r.stderr
