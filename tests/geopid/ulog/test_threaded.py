"""The threaded writer: off the hot path, drops instead of blocking, survives a failing disk;
``open_log`` and PX4's file names; the cost per sample."""

from __future__ import annotations

import logging
import os
import random
import re
import threading
import time
from datetime import UTC, datetime
from typing import Any

import pytest

from geopid.ulog import open_log
from geopid.ulog import topics as T
from geopid.ulog.errors import ULogError
from geopid.ulog.format import Topic
from geopid.ulog.names import create_log_file, log_file_name
from geopid.ulog.threaded import ThreadedULogWriter
from geopid.ulog.writer import ULogWriter
from tests.geopid.ulog.reading import assert_topic_data, random_sample, read_quietly

ATT = T.VEHICLE_ATTITUDE
Q = ATT.composer("q")


def _threaded(path, topics=(ATT,), **kw) -> tuple[ULogWriter, ThreadedULogWriter]:
    w = ULogWriter(path, 0)
    w.add_formats(topics)
    return w, ThreadedULogWriter(w, **kw)


def test_threaded_round_trip(tmp_path):
    path = tmp_path / "t.ulg"
    topics = (ATT, T.VEHICLE_LOCAL_POSITION, T.SIM_GROUND_TRUTH)
    _, tw = _threaded(path, topics, flush_interval_s=0.01)
    rng = random.Random(5)
    samples: dict[Topic, list[tuple[int, tuple[Any, ...]]]] = {t: [] for t in topics}
    for k in range(500):
        for t in topics:
            s = random_sample(t, rng)
            assert tw.write(t, 250 * k, s)
            samples[t].append((250 * k, s))
    assert tw.log(3, 10, "an error")
    assert tw.parameter_changed("X", 1)
    assert tw.add_info("late", "info")
    stats = tw.close()
    assert stats.messages == 1503 and stats.dropped == 0 and not stats.failed
    assert stats.bytes_written == path.stat().st_size
    u = read_quietly(path)
    for t in topics:
        assert_topic_data(u, t, samples[t])
    assert [(m.log_level, m.message) for m in u.logged_messages] == [(ord("3"), "an error")]
    assert u.msg_info_dict["late"] == "info"
    assert tw.close() == stats  # idempotent
    assert not tw.write(ATT, 10**9, Q((1.0, 0.0, 0.0, 0.0)))  # after close: dropped, no exception
    assert tw.stats().dropped == 1


def test_a_flood_against_a_stalled_disk_drops_and_never_blocks(tmp_path, monkeypatch):
    path = tmp_path / "flood.ulg"
    w, tw = _threaded(path, max_queue_bytes=16 * 1024, flush_interval_s=0.005)
    gate = threading.Event()
    fallback = threading.Timer(60.0, gate.set)  # a blocking write() would otherwise hang the test
    fallback.start()
    real_write = w.write_chunk

    def stalled(chunk):
        gate.wait()
        real_write(chunk)

    monkeypatch.setattr(w, "write_chunk", stalled)
    accepted = []
    n = 20_000  # ~1 MB of samples against a 16 KiB queue
    for k in range(n):
        s = Q((1.0, 0.0, 0.0, k / n))
        if tw.write(ATT, 1000 * k, s):
            accepted.append((1000 * k, s))
    flooded_while_stalled = not gate.is_set()
    gate.set()  # the disk comes back
    fallback.cancel()
    time.sleep(0.05)
    for k in range(n, n + 10):  # after the stall: accepted again, the gap marked first
        s = Q((1.0, 0.0, 0.0, 1.0))
        if tw.write(ATT, 1000 * k, s):
            accepted.append((1000 * k, s))
    stats = tw.close()
    print(f"\nflood: {stats.messages} queued, {stats.dropped} dropped in {stats.dropouts} dropout(s)")
    assert flooded_while_stalled, "write() waited for the disk"
    assert stats.dropped > n // 2
    assert stats.messages + stats.dropped == n + 10
    assert stats.dropouts >= 1
    u = read_quietly(path)
    assert_topic_data(u, ATT, accepted)
    assert len(u.dropouts) == stats.dropouts
    assert all(d.duration > 0 for d in u.dropouts)


def test_a_disk_failing_mid_flight_is_a_warning_and_a_counted_stop(tmp_path, caplog):
    path = tmp_path / "full.ulg"
    w, tw = _threaded(path, flush_interval_s=0.005)
    before = []
    for k in range(100):
        s = Q((1.0, 0.0, 0.0, k / 100))
        assert tw.write(ATT, 1000 * k, s)
        before.append((1000 * k, s))
    deadline = time.monotonic() + 30
    while w.bytes_written < 100 * (3 + 2 + ATT.payload_size) and time.monotonic() < deadline:
        time.sleep(0.005)
    full = os.open("/dev/full", os.O_WRONLY)
    os.dup2(full, w.fileno())  # from now on every write of the writer fails with ENOSPC
    os.close(full)
    with caplog.at_level(logging.WARNING, logger="geopid.ulog.threaded"):
        k = 100
        while not tw.failed and time.monotonic() < deadline:  # the producer goes on, never raises
            tw.write(ATT, 1000 * k, Q((1.0, 0.0, 0.0, 0.0)))
            k += 1
            time.sleep(0.0005)
        assert tw.failed
        assert not tw.write(ATT, 1000 * k, Q((1.0, 0.0, 0.0, 0.0)))
        stats = tw.close()
    assert stats.failed and "No space left on device" in (stats.error or "")
    assert stats.dropped >= 1
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "ULog logging stopped" in warnings[0] and "No space left" in warnings[0]
    assert_topic_data(read_quietly(path), ATT, before)  # what reached the disk before stays readable


def test_open_log_names_the_file_as_px4_and_never_reuses_a_name(tmp_path):
    when = datetime(2026, 3, 4, 5, 6, 7, tzinfo=UTC)
    logs = [
        open_log(tmp_path, 0, [ATT], info={"sys_name": "geopid-sim"}, parameters={"P": 1.0}, utc=when) for _ in range(3)
    ]
    paths = [lg.path for lg in logs]
    for lg in logs:
        lg.write(ATT, 5, Q((1.0, 0.0, 0.0, 0.0)))
        lg.close()
    assert [p.relative_to(tmp_path).as_posix() for p in paths] == [
        "2026-03-04/05_06_07.ulg",
        "2026-03-04/05_06_07_1.ulg",
        "2026-03-04/05_06_07_2.ulg",
    ]
    for p in paths:
        u = read_quietly(p)
        assert u.msg_info_dict["sys_name"] == "geopid-sim" and u.initial_parameters == {"P": 1.0}
    local = datetime(2026, 3, 4, 7, 6, 7).astimezone()  # any zone: the name is UTC
    assert log_file_name(local) == local.astimezone(UTC).strftime("%H_%M_%S.ulg")
    path, fd = create_log_file(tmp_path / "now")
    os.close(fd)
    assert re.fullmatch(r"\d{4}-\d\d-\d\d/\d\d_\d\d_\d\d(_\d+)?\.ulg", path.relative_to(tmp_path / "now").as_posix())


def test_an_unwritable_directory_is_one_clear_error_at_open(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    with pytest.raises(
        ULogError, match=r"cannot create the log directory .*not_a_dir/\d{4}-\d\d-\d\d: Not a directory"
    ):
        open_log(blocker, 0, [ATT])
    with pytest.raises(ULogError, match="cannot write ULog file /dev/full: No space left on device"):
        ThreadedULogWriter(ULogWriter("/dev/full", 0))


def test_cost_per_sample(tmp_path):
    """10 topics at 250 Hz, 4 s simulated: the producer's cost per sample (printed, not asserted)."""
    topics = T.PX4_TOPICS[:10]
    lg = open_log(tmp_path, 0, topics)
    values = {t: t.defaults for t in topics}
    n_steps = 1000  # 4 s at 250 Hz
    t0 = time.perf_counter()
    for k in range(n_steps):
        ts = 4000 * k
        for t in topics:
            lg.write(t, ts, values[t])
    producer = time.perf_counter() - t0
    comp = T.VEHICLE_LOCAL_POSITION.composer("x", "y", "z", "vx", "vy", "vz", "xy_valid", "z_valid")
    t0 = time.perf_counter()
    for _ in range(n_steps):
        comp((1.0, 2.0, 3.0, 4.0, 5.0, 6.0, True, True))
    composing = time.perf_counter() - t0
    stats = lg.close()
    n = n_steps * len(topics)
    assert stats.messages == n and stats.dropped == 0
    print(
        f"\nULog cost: {producer / n * 1e6:.2f} us per sample in the producer "
        f"({producer / n_steps * 1e6:.1f} us per 10-topic step, {producer / 4 * 100:.2f} % of one core at 250 Hz); "
        f"a composer for 8 of vehicle_local_position's fields {composing / n_steps * 1e6:.2f} us; "
        f"{stats.bytes_written / 4 / 1024:.0f} KiB/s of log"
    )
