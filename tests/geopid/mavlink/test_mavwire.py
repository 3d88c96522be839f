"""geopid.mavlink.wire's fast decode equals pymavlink's generic parse, and refuses what pymavlink would refuse.

For every message type the companion and the vehicle decode per tick (and, sampled,
every other type of the dialect without ``char`` fields), hypothesis draws random
field values; the frame pymavlink packs is decoded by :func:`geopid.mavlink.wire.decode_frame`
and by pymavlink's ``parse_buffer``, and the two message objects must be the same:
class, every field (floats bit for bit, NaN included), raw frame, payload, CRC,
header, source ids, sequence. A wrong CRC, a frame cut short or with bytes after
it, MAVLink 1 and unknown incompat flags are never decoded here (None: the caller
falls back to pymavlink). Signed frames decode to the same message as pymavlink
without a key, with the signature left in the raw frame for geopid.mavlink.signing's Verifier.
"""

from __future__ import annotations

import struct
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from geopid.mavlink.signing import Verdict, Verifier, configure_sender, parse_key
from geopid.mavlink.wire import AVAILABLE, HEADER_LEN, SIGNATURE_LEN, FastDecoder, decode_frame, decoders_for


def test_the_fast_path_is_available() -> None:
    """fastcrc is a dependency (pyproject.toml): without it every frame would silently take
    pymavlink's slow path and the tests below would compare nothing."""
    assert AVAILABLE
    assert decoders_for((M.MAVLink_odometry_message,))


# What the companion reads every tick or often, and what the vehicle reads from it.
COMPANION_RX = (
    M.MAVLink_odometry_message,
    M.MAVLink_heartbeat_message,
    M.MAVLink_command_ack_message,
    M.MAVLink_sys_status_message,
    M.MAVLink_extended_sys_state_message,
    M.MAVLink_actuator_output_status_message,
    M.MAVLink_attitude_quaternion_message,
    M.MAVLink_local_position_ned_message,
)
VEHICLE_RX = (
    M.MAVLink_set_actuator_control_target_message,
    M.MAVLink_set_attitude_target_message,
    M.MAVLink_hil_actuator_controls_message,
    M.MAVLink_set_position_target_local_ned_message,
    M.MAVLink_heartbeat_message,
    M.MAVLink_command_long_message,
)
USED = tuple(dict.fromkeys(COMPANION_RX + VEHICLE_RX))
ALL_NO_CHAR = tuple(cls for _, cls in sorted(M.mavlink_map.items()) if "char" not in cls.fieldtypes)
DECODERS = decoders_for(ALL_NO_CHAR)
KEY = parse_key(b"42" * 32)

_INTS = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint8_t_mavlink_version": (0, 255),
}


def _scalar(ftype: str) -> st.SearchStrategy[Any]:
    if ftype == "float":
        # Zeros often: trailing zero fields are what MAVLink 2 truncates.
        return st.one_of(st.just(0.0), st.floats(width=32, allow_nan=True, allow_infinity=True))
    if ftype == "double":
        return st.one_of(st.just(0.0), st.floats(allow_nan=True, allow_infinity=True))
    lo, hi = _INTS[ftype]
    return st.one_of(st.just(0), st.integers(lo, hi))


@st.composite
def messages(draw: st.DrawFn, classes: tuple[type, ...]) -> Any:
    """A message of one of ``classes`` with random field values (constructor order)."""
    cls = draw(st.sampled_from(classes))
    args = []
    for ftype, order in zip(cls.fieldtypes, cls.orders):  # constructor order; array_lengths is wire order
        n = cls.array_lengths[order]
        s = _scalar(ftype)
        args.append(draw(st.lists(s, min_size=n, max_size=n)) if n else draw(s))
    return cls(*args)


def _senders() -> st.SearchStrategy[tuple[int, int, int, bool]]:
    """(sysid, compid, seq, signed)."""
    return st.tuples(st.integers(1, 255), st.integers(0, 255), st.integers(0, 255), st.booleans())


def pack(msg: Any, sysid: int, compid: int, seq: int, signed: bool) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    if signed:
        configure_sender(mav, KEY, link_id=3)
    return bytes(msg.pack(mav))


def pymavlink_parse(frame: bytes) -> Any:
    """pymavlink's own decode of one frame, without a key (as both programs' parsers run)."""
    ref = M.MAVLink(None)
    ref.robust_parsing = True
    msgs = ref.parse_buffer(frame) or []
    assert len(msgs) == 1, msgs
    return msgs[0]


def _bits(v: Any) -> Any:
    """Floats by their bit pattern (NaN == NaN), recursively."""
    if isinstance(v, float):
        return struct.pack("<d", v)
    if isinstance(v, (list, tuple)):
        return [_bits(x) for x in v]
    if isinstance(v, bytearray):
        return bytes(v)
    if isinstance(v, M.MAVLink_header):
        return vars(v)
    return v


def assert_same(m: Any, r: Any) -> None:
    assert type(m) is type(r) and m.get_type() == r.get_type()
    assert {k: _bits(v) for k, v in vars(m).items()} == {k: _bits(v) for k, v in vars(r).items()}
    for name in m.get_fieldnames():  # field types too (lists stay lists, ints stay ints)
        assert type(getattr(m, name)) is type(getattr(r, name)), name
    assert bytes(m.get_msgbuf()) == bytes(r.get_msgbuf()) and bytes(m.get_payload()) == bytes(r.get_payload())
    assert m.get_crc() == r.get_crc() and vars(m.get_header()) == vars(r.get_header())
    assert (m.get_srcSystem(), m.get_srcComponent(), m.get_seq(), m.get_msgId(), m.get_signed()) == (
        r.get_srcSystem(),
        r.get_srcComponent(),
        r.get_seq(),
        r.get_msgId(),
        r.get_signed(),
    )


_SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_SETTINGS
@given(msg=messages(USED), sender=_senders())
def test_used_messages_decode_as_pymavlink(msg: Any, sender: tuple[int, int, int, bool]) -> None:
    frame = pack(msg, *sender)
    m = decode_frame(frame, DECODERS)
    assert m is not None
    assert_same(m, pymavlink_parse(frame))


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=messages(ALL_NO_CHAR), sender=_senders())
def test_every_char_free_type_decodes_as_pymavlink(msg: Any, sender: tuple[int, int, int, bool]) -> None:
    frame = pack(msg, *sender)
    m = decode_frame(frame, DECODERS)
    assert m is not None
    assert_same(m, pymavlink_parse(frame))


@_SETTINGS
@given(msg=messages(USED), sender=_senders(), data=st.data())
def test_wrong_crc_or_any_flipped_bit_is_not_decoded(
    msg: Any, sender: tuple[int, int, int, bool], data: st.DataObject
) -> None:
    frame = bytearray(pack(msg, *sender))
    plen = frame[1]
    # A bit in the CRC-covered part (header after the magic, payload) or in the CRC itself.
    pos = data.draw(st.integers(1, HEADER_LEN + plen + 1))
    frame[pos] ^= 1 << data.draw(st.integers(0, 7))
    bad = bytes(frame)
    got = decode_frame(bad, DECODERS)
    if pos in (7, 8, 9):
        # Another message id: another CRC_EXTRA. Only a CRC collision could decode it, and then
        # pymavlink decodes the very same message: never accepted where pymavlink refuses.
        assert got is None or (assert_same(got, pymavlink_parse(bad)) is None)
        return
    assert got is None
    if pos >= 3:  # the frame's shape is unchanged (not the length or incompat flags): pymavlink refuses it too
        ref = M.MAVLink(None)
        ref.robust_parsing = True
        assert all(r.get_type() == "BAD_DATA" for r in ref.parse_buffer(bad) or [])


def test_crc_covers_crc_extra() -> None:
    """A frame whose CRC was computed without CRC_EXTRA (another dialect's message) is refused."""
    msg = M.MAVLink_odometry_message(1, 1, 1, 0.0, 0.0, 0.0, [1.0, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0.0] * 21, [0.0] * 21)
    frame = bytearray(pack(msg, 1, 1, 0, False))
    plen = frame[1]
    crc = M.mcrf4xx(bytes(frame[1 : HEADER_LEN + plen]), 0xFFFF)  # no CRC_EXTRA
    frame[HEADER_LEN + plen : HEADER_LEN + plen + 2] = struct.pack("<H", crc)
    assert decode_frame(bytes(frame), DECODERS) is None


@_SETTINGS
@given(msg=messages(USED), sender=_senders(), cut=st.integers(1, 40))
def test_short_long_and_foreign_frames_are_left_to_pymavlink(
    msg: Any, sender: tuple[int, int, int, bool], cut: int
) -> None:
    frame = pack(msg, *sender)
    assert decode_frame(frame[: max(0, len(frame) - cut)], DECODERS) is None  # cut short
    assert decode_frame(frame + b"\x00" * cut, DECODERS) is None  # bytes after the frame
    assert decode_frame(frame + frame, DECODERS) is None  # two frames in one datagram
    unknown_flag = bytearray(frame)
    unknown_flag[2] |= 0x02  # an incompat flag we do not know: pymavlink drops the frame
    assert decode_frame(bytes(unknown_flag), DECODERS) is None
    assert decode_frame(frame, {}) is None  # no decoder for the type


def test_mavlink1_is_left_to_pymavlink() -> None:
    mav = M.MAVLink(None, 1, 1)
    frame = bytes(M.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(mav, force_mavlink1=True))
    assert frame[0] == 0xFE and decode_frame(frame, DECODERS) is None


@pytest.mark.parametrize("cls", USED, ids=lambda c: c.msgname)
def test_truncated_payload_is_zero_padded_as_pymavlink(cls: type) -> None:
    """All-zero fields after the first: MAVLink 2 sends a 1-byte payload; both decoders pad it back."""
    args = []
    for ftype, order in zip(cls.fieldtypes, cls.orders):
        n = cls.array_lengths[order]
        z = 0.0 if ftype in ("float", "double") else 0
        args.append([z] * n if n else z)
    frame = pack(cls(*args), 7, 1, 9, False)
    assert frame[1] == 1 and frame[1] < cls.unpacker.size  # pymavlink keeps at least one payload byte
    m = decode_frame(frame, DECODERS)
    assert m is not None
    assert_same(m, pymavlink_parse(frame))


@_SETTINGS
@given(msg=messages(USED), extra=st.binary(min_size=1, max_size=8))
def test_longer_payload_is_cut_as_pymavlink(msg: Any, extra: bytes) -> None:
    """A payload longer than this dialect's message (a newer dialect's extension fields): cut to size."""
    frame = bytearray(pack(msg, 1, 1, 0, False))
    plen = frame[1]
    payload = frame[HEADER_LEN : HEADER_LEN + plen]
    payload += bytes(msg.unpacker.size - plen) + extra  # untruncate, then extend
    if len(payload) > 255:
        return
    body = bytes(frame[:HEADER_LEN]) + bytes(payload)
    body = body[:1] + bytes((len(payload),)) + body[2:]
    crc = M.mcrf4xx(body[1:] + bytes((msg.crc_extra,)), 0xFFFF)
    long_frame = body + struct.pack("<H", crc)
    m = decode_frame(long_frame, DECODERS)
    assert m is not None
    assert_same(m, pymavlink_parse(long_frame))


@_SETTINGS
@given(msg=messages(USED), sender=_senders())
def test_signed_frames_keep_the_signature_for_the_verifier(msg: Any, sender: tuple[int, int, int, bool]) -> None:
    sysid, compid, seq, _ = sender
    frame = pack(msg, sysid, compid, seq, True)
    assert frame[2] & M.MAVLINK_IFLAG_SIGNED and len(frame) == HEADER_LEN + frame[1] + 2 + SIGNATURE_LEN
    m = decode_frame(frame, DECODERS)
    assert m is not None
    assert_same(m, pymavlink_parse(frame))
    assert not m.get_signed()  # not judged here
    assert Verifier(KEY).check(m.get_msgbuf()) is Verdict.ACCEPTED
    forged = bytearray(frame)
    forged[-1] ^= 0x01  # the signature, not covered by the CRC: decoded, and refused by the Verifier
    f = decode_frame(bytes(forged), DECODERS)
    assert f is not None and Verifier(KEY).check(f.get_msgbuf()) is Verdict.BAD_SIGNATURE


def test_char_types_are_refused() -> None:
    with pytest.raises(ValueError, match="char"):
        FastDecoder(M.MAVLink_statustext_message)
