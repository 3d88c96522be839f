"""``ULogWriter`` files as pyulog (the reference reader) and its ``ulog_info`` tool read them."""

from __future__ import annotations

import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from geopid.ulog import messages
from geopid.ulog import topics as T
from geopid.ulog.errors import ULogError
from geopid.ulog.format import CHAR, F32, I8, I32, U8, U64, Field, Topic
from geopid.ulog.session import write_definitions
from geopid.ulog.writer import ULogWriter
from tests.geopid.ulog.reading import assert_topic_data, random_sample, read_quietly

INFO: dict[str, str | int | float] = {
    "sys_name": "geopid-sim",
    "ver_sw": "0123456789abcdef0123456789abcdef01234567",
    "ver_hw": "GEOPID_SITL",
    "sys_uuid": "0000000100020003",
    "time_ref_utc": 0,
    "ver_sw_release": 0x010F00FF,
}
PARAMS: dict[str, int | float] = {
    "MC_ROLLRATE_P": 0.15,
    "MC_PITCH_P": 6.5,
    "COM_RC_IN_MODE": 4,
    "SYS_AUTOSTART": 4001,
    "NEG": -3,
}


def _flight(path: Path, topics=T.ALL_TOPICS, n: int = 60, seed: int = 1, **kw):
    """A file with every topic, random samples, strings, a parameter change; returns what went in."""
    rng = random.Random(seed)
    start = 1_000_000
    samples: dict[Topic, list] = {t: [] for t in topics}
    logs: list[tuple[int, int, str]] = []
    with ULogWriter(path, start, **kw) as w:
        write_definitions(w, topics, INFO, PARAMS)
        for k in range(n):
            ts = start + 4000 * k
            for t in topics:
                s = random_sample(t, rng)
                w.write(t, ts, s)
                samples[t].append((ts, s))
            if k % 7 == 0:
                level = k % 8
                text = f"step {k}: état ok"  # non-ASCII survives (UTF-8)
                w.log(level, ts, text)
                logs.append((level, ts, text))
            if k == n // 2:
                w.parameter_changed("MC_PITCH_P", 7.25)
                w.parameter_changed("COM_RC_IN_MODE", 1)
    return samples, logs


def test_pyulog_reads_everything_without_warnings(tmp_path):
    path = tmp_path / "flight.ulg"
    samples, logs = _flight(path, sync_interval_s=0.0, flush_bytes=8192)  # a sync message at every flush
    u = read_quietly(path)
    assert u.start_timestamp == 1_000_000
    assert {d.name for d in u.data_list} == {t.name for t in T.ALL_TOPICS}
    for t in T.ALL_TOPICS:
        assert_topic_data(u, t, samples[t])
    # parameters: int32_t stay ints, floats to float32
    assert u.initial_parameters.keys() == PARAMS.keys()
    for name, value in PARAMS.items():
        got = u.initial_parameters[name]
        if isinstance(value, int):
            assert got == value and isinstance(got, int)
        else:
            assert got == np.float32(value)
    assert [(name, value) for _, name, value in u.changed_parameters] == [("MC_PITCH_P", 7.25), ("COM_RC_IN_MODE", 1)]
    # logged strings: level as the ASCII digit, timestamp, text
    assert [(m.log_level - ord("0"), m.timestamp, m.message) for m in u.logged_messages] == logs
    assert u.logged_messages[0].log_level_str() == "EMERGENCY"
    # info: the keys PX4 writes, with their types
    assert u.msg_info_dict == INFO
    assert u._msg_info_dict_types["time_ref_utc"] == "int32_t"
    assert u._msg_info_dict_types["ver_sw_release"] == "uint32_t"
    assert u.get_version_info_str() == "v1.15.0"
    assert u._sync_seq_cnt > 0  # sync messages are there and read without complaint
    assert u.dropouts == []


def test_formats_in_the_file_are_the_topics(tmp_path):
    path = tmp_path / "f.ulg"
    _flight(path, n=2)
    u = read_quietly(path)
    for t in T.ALL_TOPICS:
        fmt = u.message_formats[t.name]
        assert [(typ, n, name) for typ, n, name in fmt.fields] == [
            (f.type if isinstance(f.type, str) else f.type.name, f.length, f.name) for f in t.fields
        ]


def test_flag_bits_first_and_header(tmp_path):
    path = tmp_path / "h.ulg"
    with ULogWriter(path, 123456789):
        pass
    raw = path.read_bytes()
    assert raw[:8] == b"ULog\x01\x12\x35\x01"
    assert int.from_bytes(raw[8:16], "little") == 123456789
    assert raw[16:19] == (40).to_bytes(2, "little") + b"B"
    assert raw[19:59] == bytes(40)
    u = read_quietly(path)
    assert u.data_list == [] and u.start_timestamp == 123456789


def test_multi_instances_tagged_strings_nested_and_char(tmp_path):
    report = Topic("esc_report", [Field("timestamp", U64), Field("esc_rpm", I32), Field("esc_power", I8)], nested=True)
    status = Topic(
        "esc_status", [Field("timestamp", U64), Field("esc_count", U8), Field("esc", report, 2), Field("name", CHAR, 5)]
    )
    gyro = Topic("sensor_gyro", [Field("timestamp", U64), Field("x", F32)])
    path = tmp_path / "m.ulg"
    rng = random.Random(3)
    esc, g0, g1 = [], [], []
    with ULogWriter(path, 0) as w:
        w.add_formats([status, gyro])
        w.add_info_multiple("perf_counter_preflight", "part one ", continued=False)
        w.add_info_multiple("perf_counter_preflight", "part two", continued=True)
        for k in range(20):
            s = random_sample(status, rng)
            w.write(status, 100 * k, s)
            esc.append((100 * k, s))
            w.write(gyro, 100 * k, (float(k),), multi_id=0)
            w.write(gyro, 100 * k + 1, (float(-k),), multi_id=1)
            g0.append((100 * k, (float(k),)))
            g1.append((100 * k + 1, (float(-k),)))
        w.log(4, 5, "tagged", tag=7)
    u = read_quietly(path)
    assert_topic_data(u, status, esc)
    assert_topic_data(u, gyro, g0, multi_id=0)
    assert_topic_data(u, gyro, g1, multi_id=1)
    [tagged] = u.logged_messages_tagged[7]
    assert (tagged.log_level, tagged.timestamp, tagged.message) == (ord("4"), 5, "tagged")
    assert u.msg_info_multiple_dict["perf_counter_preflight"] == [["part one ", "part two"]]


def test_flush_policy_writes_whole_messages_before_close(tmp_path):
    path = tmp_path / "p.ulg"
    w = ULogWriter(path, 0, flush_bytes=4096, flush_interval_s=60.0)
    w.add_format(T.VEHICLE_ATTITUDE)
    c = T.VEHICLE_ATTITUDE.composer("q")
    for k in range(200):
        w.write(T.VEHICLE_ATTITUDE, k, c((1.0, 0.0, 0.0, k / 200)))
    # not closed: what is on disk already is a readable log of a prefix of the samples
    u = read_quietly(path)
    rows = len(u.get_dataset("vehicle_attitude").data["timestamp"])
    assert 0 < rows < 200
    assert path.stat().st_size - w.bytes_written == 0
    w.close()
    assert len(read_quietly(path).get_dataset("vehicle_attitude").data["timestamp"]) == 200


def test_definitions_are_flushed_when_data_begins(tmp_path):
    path = tmp_path / "d.ulg"
    w = ULogWriter(path, 0, flush_interval_s=60.0)
    write_definitions(w, T.PX4_TOPICS, INFO, PARAMS)
    w.begin_data()
    u = read_quietly(path)  # the file is complete up to here, before any data or close
    assert u.msg_info_dict["sys_name"] == "geopid-sim" and u.initial_parameters == pytest.approx(PARAMS)
    w.close()


def test_misuse_is_a_clear_error(tmp_path):
    w = ULogWriter(tmp_path / "e.ulg", 0)
    w.add_format(T.VEHICLE_ATTITUDE)
    with pytest.raises(ULogError, match="has no format in this log"):
        w.write(T.VEHICLE_STATUS, 0, T.VEHICLE_STATUS.defaults)
    with pytest.raises(ULogError, match="bad sample"):
        w.write(T.VEHICLE_ATTITUDE, 0, (1.0, 2.0))
    with pytest.raises(ULogError, match="not allowed once the log is in its data section"):
        w.add_format(T.VEHICLE_STATUS)
    with pytest.raises(ULogError, match="log level 9"):
        w.log(9, 0, "x")
    w.close()
    w.close()  # idempotent
    with pytest.raises(ULogError, match="closed"):
        w.write(T.VEHICLE_ATTITUDE, 0, T.VEHICLE_ATTITUDE.defaults)


def test_open_errors_are_ulog_errors(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    with pytest.raises(ULogError, match=r"cannot create ULog file .*a_file/x\.ulg: Not a directory"):
        ULogWriter(blocker / "x.ulg", 0)
    with pytest.raises(ULogError, match="cannot write ULog file /dev/full: No space left on device"):
        ULogWriter("/dev/full", 0)


def test_messages_encoders_bounds():
    assert messages.dropout(70000) == b"\x02\x00O\xff\xff"
    assert messages.dropout(-5) == b"\x02\x00O\x00\x00"
    assert messages.sync() == b"\x08\x00S" + messages.SYNC_MAGIC
    with pytest.raises(ULogError, match="neither int32_t nor float"):
        messages.parameter("X", 1, "double")
    with pytest.raises(ULogError, match="does not fit int32_t"):
        messages.info("big", 2**40)
    long_text = "é" * 40000  # 80000 UTF-8 bytes: cut to the message limit on a character boundary
    raw = messages.logged_string(6, 0, long_text)
    assert len(raw) - 3 <= messages.MAX_MESSAGE_SIZE
    raw[12:].decode("utf-8")


def test_ulog_info_lists_the_topics(tmp_path):
    path = tmp_path / "i.ulg"
    _flight(path, n=3)
    tool = Path(sys.executable).with_name("ulog_info")
    out = subprocess.run([str(tool), str(path)], capture_output=True, text=True, timeout=120, check=True)
    assert out.stderr == ""
    for t in T.ALL_TOPICS:
        assert f" {t.name} (" in out.stdout, t.name
    assert "sys_name: geopid-sim" in out.stdout
    params = subprocess.run(
        [str(tool.with_name("ulog_params")), str(path)], capture_output=True, text=True, timeout=120, check=True
    )
    assert "SYS_AUTOSTART,4001" in params.stdout.replace(" ", "")
