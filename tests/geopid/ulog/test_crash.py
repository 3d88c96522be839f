"""A log cut at any byte (a crash mid-write) still reads, up to its last complete message."""

from __future__ import annotations

import contextlib
import io
import random
import struct
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyulog import ULog
from pyulog.exceptions import ULogException

from geopid.ulog import topics as T
from geopid.ulog.format import Topic
from geopid.ulog.messages import HEADER_SIZE, MSG_ADD_LOGGED, MSG_DATA, MSG_LOGGING
from geopid.ulog.session import write_definitions
from geopid.ulog.writer import ULogWriter
from tests.geopid.ulog.reading import assert_topic_data, random_sample, read_quietly

TOPICS = (T.VEHICLE_ATTITUDE, T.VEHICLE_LOCAL_POSITION, T.ACTUATOR_MOTORS, T.VEHICLE_STATUS, T.SIM_GROUND_TRUTH)


def _messages(raw: bytes) -> list[tuple[int, int, int, bytes]]:
    """(start, end, type, body) of every message after the header: our own walk of the file."""
    out = []
    pos = HEADER_SIZE
    while pos + 3 <= len(raw):
        size, kind = struct.unpack_from("<HB", raw, pos)
        end = pos + 3 + size
        out.append((pos, end, kind, raw[pos + 3 : end]))
        pos = end
    assert pos == len(raw), "the writer left a partial message"
    return out


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = tmp_path_factory.mktemp("crash") / "full.ulg"
    rng = random.Random(7)
    samples: dict[Topic, list[tuple[int, tuple[Any, ...]]]] = {t: [] for t in TOPICS}
    with ULogWriter(path, 0, flush_bytes=2048, sync_interval_s=0.0) as w:
        write_definitions(w, TOPICS, {"sys_name": "geopid-sim"}, {"MC_ROLL_P": 6.5})
        for k in range(40):
            for t in TOPICS:
                s = random_sample(t, rng)
                w.write(t, 1000 * k, s)
                samples[t].append((1000 * k, s))
            if k % 5 == 0:
                w.log(6, 1000 * k, f"message {k}")
            if k == 20:
                w.dropout(12)
                w.parameter_changed("MC_ROLL_P", 7.0)
    raw = path.read_bytes()
    msgs = _messages(raw)
    # The definitions and every subscription go to the file in one write (ULogWriter.begin_data);
    # from the end of that block on, any cut must read cleanly.
    first_data = next(end for _, end, kind, _ in msgs if kind in (MSG_ADD_LOGGED, MSG_LOGGING))
    return raw, msgs, first_data, samples


def _msg_ids(msgs):
    """msg_id -> topic, from the subscription messages."""
    ids = {}
    by_name = {t.name: t for t in TOPICS}
    for _, _, kind, body in msgs:
        if kind == MSG_ADD_LOGGED:
            _, msg_id = struct.unpack_from("<BH", body)
            ids[msg_id] = by_name[body[3:].decode()]
    return ids


def _read_cut(raw: bytes, cut: int):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cut.ulg"
        p.write_bytes(raw[:cut])
        return read_quietly(p)


def test_the_whole_file_reads(flight):
    raw, _, _, samples = flight
    u = _read_cut(raw, len(raw))
    for t in TOPICS:
        assert_topic_data(u, t, samples[t])
    assert len(u.dropouts) == 1 and u.dropouts[0].duration == 12


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_a_cut_in_the_data_section_reads_up_to_the_last_complete_message(flight, data):
    raw, msgs, first_data, samples = flight
    cut = data.draw(st.integers(min_value=first_data, max_value=len(raw)), label="cut")
    u = _read_cut(raw, cut)  # no warning, no corruption flag
    complete = [msg for msg in msgs if msg[1] <= cut]
    ids = _msg_ids(complete)
    counts = {t: 0 for t in TOPICS}
    for _, _, kind, body in complete:
        if kind == MSG_DATA:
            counts[ids[struct.unpack_from("<H", body)[0]]] += 1
    for t in TOPICS:
        if counts[t]:
            assert_topic_data(u, t, samples[t][: counts[t]])
        else:
            assert all(d.name != t.name for d in u.data_list)
    assert len(u.logged_messages) == sum(1 for msg in complete if msg[2] == MSG_LOGGING)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_a_cut_in_the_first_block_still_opens(flight, data):
    """Inside the definitions block (one write at start, so only a machine crash cuts it) pyulog
    opens the file without data; it may report the torn message."""
    raw, _, first_data, _ = flight
    cut = data.draw(st.integers(min_value=HEADER_SIZE, max_value=first_data), label="cut")
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cut.ulg"
        p.write_bytes(raw[:cut])
        with contextlib.redirect_stdout(io.StringIO()):  # pyulog may report the torn message
            u = ULog(str(p))
    assert u.data_list == []


def test_a_cut_inside_the_header_is_not_a_log(flight):
    raw = flight[0]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cut.ulg"
        p.write_bytes(raw[:10])
        with pytest.raises(ULogException):
            ULog(str(p))
