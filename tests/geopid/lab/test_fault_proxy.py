"""The UDP fault-injection proxy (scripts/udp_fault_proxy.py): faults as configured, seeded, per direction.

Two plain UDP sockets stand for the companion (client) and the vehicle (server);
datagrams carry a sequence number so that loss, order, duplication and delay can
be read off what arrives.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geopid.lab.fault_proxy import DOWN, UP, FaultProxy, LinkFaults, _Direction, parse_address

ROOT = Path(__file__).resolve().parents[3]


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    s.settimeout(0.5)
    return s


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Rig:
    """client socket <-> proxy <-> server socket."""

    def __init__(self, up: LinkFaults | None = None, down: LinkFaults | None = None, seed: int = 0) -> None:
        self.client = _sock()
        self.server = _sock()
        server_bind = ("127.0.0.1", _free_port())
        self.proxy = FaultProxy(
            server_bind, self.client.getsockname(), self.server.getsockname(), up=up, down=down, seed=seed
        ).start()
        self.server_bind = server_bind

    def close(self) -> None:
        self.proxy.stop()
        self.client.close()
        self.server.close()

    def send_up(self, n: int, pace_every: int = 50, size: int = 32) -> None:
        for i in range(n):
            self.client.sendto(struct.pack("<I", i) + bytes(size - 4), self.proxy.client_local)
            if pace_every and i % pace_every == pace_every - 1:
                time.sleep(0.002)

    def send_down(self, n: int, pace_every: int = 50) -> None:
        for i in range(n):
            self.server.sendto(struct.pack("<I", i) + bytes(28), self.server_bind)
            if pace_every and i % pace_every == pace_every - 1:
                time.sleep(0.002)

    @staticmethod
    def collect(sock: socket.socket, quiet: float = 0.3, limit: float = 10.0) -> list[tuple[int, float, bytes]]:
        out = []
        sock.settimeout(quiet)
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                break
            out.append((struct.unpack("<I", data[:4])[0], time.monotonic(), data))
        return out


@pytest.fixture
def rig_factory():
    rigs: list[Rig] = []

    def make(**kw) -> Rig:
        r = Rig(**kw)
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()


def test_clean_forwarding_both_ways_and_peer_learning(rig_factory) -> None:
    rig = rig_factory()
    rig.send_up(300)
    got = [s for s, _, _ in rig.collect(rig.server)]
    assert got == list(range(300))
    rig.send_down(300)
    got = [s for s, _, _ in rig.collect(rig.client)]
    assert got == list(range(300))
    st_ = rig.proxy.stats()
    assert st_[UP]["received"] == st_[UP]["delivered"] == 300
    assert st_[DOWN]["received"] == st_[DOWN]["delivered"] == 300
    # The server side answers whoever spoke last (PX4-style): a server on another port is learned.
    other = _sock()
    try:
        other.sendto(b"\x07\x00\x00\x00hello", rig.server_bind)
        assert rig.collect(rig.client)[0][0] == 7
        rig.send_up(1)
        assert rig.collect(other)[0][0] == 0
    finally:
        other.close()


def test_loss_is_seeded_per_direction_and_counted(rig_factory) -> None:
    n = 3000
    runs = []
    for _ in range(2):
        rig = rig_factory(up=LinkFaults(loss=0.2), seed=11)
        rig.send_up(n)
        got = {s for s, _, _ in rig.collect(rig.server)}
        st_ = rig.proxy.stats()[UP]
        assert st_["received"] == n
        assert len(got) == st_["delivered"] == n - st_["dropped"]
        runs.append(got)
        # Down is clean.
        rig.send_down(200)
        assert len(rig.collect(rig.client)) == 200
    assert runs[0] == runs[1]  # same seed, same packets lost
    lost = n - len(runs[0])
    assert 0.16 * n < lost < 0.24 * n  # 20 %: > 6 sigma margin (sigma = 22)
    rig = rig_factory(up=LinkFaults(loss=0.2), seed=12)
    rig.send_up(n)
    assert {s for s, _, _ in rig.collect(rig.server)} != runs[0]


def test_latency_delays_and_jitter_keeps_order(rig_factory) -> None:
    rig = rig_factory(down=LinkFaults(latency_ms=40.0, jitter_ms=20.0), seed=3)
    sent = {}
    for i in range(100):
        sent[i] = time.monotonic()
        rig.server.sendto(struct.pack("<I", i) + bytes(28), rig.server_bind)
        time.sleep(0.001)
    got = rig.collect(rig.client, quiet=0.5)
    seqs = [s for s, _, _ in got]
    assert seqs == list(range(100))  # FIFO in spite of the jitter
    delays = [t - sent[s] for s, t, _ in got]
    assert min(delays) >= 0.040 - 0.002  # never earlier than the latency
    # The other direction is undelayed: its datagrams arrive before the delayed ones would.
    assert rig.proxy.stats()[DOWN]["mean_delay_ms"] >= 40.0


def test_reordering_duplication_corruption(rig_factory) -> None:
    rig = rig_factory(up=LinkFaults(reorder=0.1, reorder_ms=15.0, duplicate=0.05, corrupt=0.05), seed=5)
    n = 1000
    payload = bytes(range(28))
    for i in range(n):
        rig.client.sendto(struct.pack("<I", i) + payload, rig.proxy.client_local)
        time.sleep(0.0005)
    got = rig.collect(rig.server, quiet=0.5)
    st_ = rig.proxy.stats()[UP]
    assert len(got) == n + st_["duplicated"]
    assert st_["duplicated"] > 20 and st_["reordered"] > 50 and st_["corrupted"] > 20
    # Corruption flips exactly one bit (of the header or the payload).
    flips = 0
    for _seq, _, data in got:
        if data[4:] != payload:
            diff = [a ^ b for a, b in zip(data[4:], payload)]
            assert sum(bin(x).count("1") for x in diff) == 1
            flips += 1
    assert 0 < flips <= st_["corrupted"] * 2  # a corrupted duplicate counts twice
    seqs = [s for s, _, _ in got]
    inversions = sum(1 for a, b in zip(seqs, seqs[1:]) if b < a)
    assert inversions > 20  # held-back datagrams were overtaken


def test_cut_drops_a_direction_for_a_while(rig_factory) -> None:
    rig = rig_factory()
    rig.proxy.cut(0.3, (UP,))
    rig.send_up(50)
    rig.send_down(50)
    assert rig.collect(rig.server, quiet=0.1) == []
    assert len(rig.collect(rig.client)) == 50
    time.sleep(0.3)
    rig.send_up(10)
    assert [s for s, _, _ in rig.collect(rig.server)] == list(range(10))
    assert rig.proxy.stats()[UP]["cut"] == 50


def test_faults_change_at_run_time(rig_factory) -> None:
    rig = rig_factory()
    rig.send_up(100)
    assert len(rig.collect(rig.server)) == 100
    rig.proxy.set_faults(up=LinkFaults(blackhole=True))
    rig.send_up(100)
    assert rig.collect(rig.server, quiet=0.1) == []
    rig.proxy.set_faults(up=LinkFaults())
    rig.send_up(100)
    assert len(rig.collect(rig.server)) == 100


def test_burst_loss_has_the_configured_rate_and_burst_length() -> None:
    d = _Direction(LinkFaults(loss=0.1, burst=4.0), seed=1)
    lost = [not d.plan(b"x", 0.0) for _ in range(200_000)]
    rate = sum(lost) / len(lost)
    runs, cur = [], 0
    for x in lost:
        if x:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    assert abs(rate - 0.1) < 0.01
    assert abs(sum(runs) / len(runs) - 4.0) < 0.3
    ind = _Direction(LinkFaults(loss=0.1), seed=1)
    lost = [not ind.plan(b"x", 0.0) for _ in range(200_000)]
    assert abs(sum(lost) / len(lost) - 0.1) < 0.005


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    loss=st.floats(0, 1),
    lat=st.floats(0, 100),
    jit=st.floats(0, 50),
    reo=st.floats(0, 1),
    dup=st.floats(0, 1),
    n=st.integers(1, 60),
)
def test_plan_invariants(loss: float, lat: float, jit: float, reo: float, dup: float, n: int) -> None:
    d = _Direction(LinkFaults(loss=loss, latency_ms=lat, jitter_ms=jit, reorder=reo, duplicate=dup), seed=0)
    last_fifo = -1.0
    total = 0
    for i in range(n):
        now = i * 1e-3
        reordered_before = d.stats.reordered
        plan = d.plan(b"abc", now)
        assert len(plan) <= 2
        total += len(plan)
        if not plan:
            continue
        due = plan[0][0]
        assert all(p == (due, b"abc") for p in plan)  # a duplicate leaves with its original
        assert due >= now + lat * 1e-3 - 1e-12  # never earlier than the latency
        if d.stats.reordered > reordered_before:
            assert due <= now + (lat + jit + 20.0) * 1e-3 + 1e-9
        else:  # FIFO: never before the previous in-order datagram, never later than needed
            assert due >= last_fifo
            assert due <= max(last_fifo, now + (lat + jit) * 1e-3) + 1e-12
            last_fifo = due
    s = d.stats
    assert s.received == n
    assert total == n - s.dropped + s.duplicated


def test_bad_configuration_is_refused() -> None:
    for kw in ({"loss": 1.5}, {"latency_ms": -1.0}, {"jitter_ms": float("nan")}, {"burst": 0.0}, {"duplicate": -0.1}):
        with pytest.raises(ValueError):
            LinkFaults(**kw)
    assert parse_address("127.0.0.1:14540") == ("127.0.0.1", 14540)
    assert parse_address("14540") == ("127.0.0.1", 14540)
    with pytest.raises(ValueError):
        parse_address("host:port")


def test_cli_forwards_and_prints_counters(tmp_path: Path) -> None:
    client, server = _sock(), _sock()
    server_port = _free_port()
    stats = tmp_path / "stats.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            str(ROOT / "scripts" / "udp_fault_proxy.py"),
            "--server-bind",
            f"127.0.0.1:{server_port}",
            "--server-peer",
            f"127.0.0.1:{server.getsockname()[1]}",
            "--client-peer",
            f"127.0.0.1:{client.getsockname()[1]}",
            "--up-loss",
            "0.5",
            "--seed",
            "2",
            "--duration",
            "3",
            "--stats",
            str(stats),
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stdout is not None
        proc.stdout.readline()
        port = int(proc.stdout.readline().split()[1])
        for i in range(400):
            client.sendto(struct.pack("<I", i), ("127.0.0.1", port))
            server.sendto(struct.pack("<I", i), ("127.0.0.1", server_port))
            if i % 50 == 49:
                time.sleep(0.002)
        up = Rig.collect(server)
        down = Rig.collect(client)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        client.close()
        server.close()
    data = json.loads(stats.read_text())
    assert data["up"]["received"] == 400 and data["down"]["received"] == 400
    assert len(up) == data["up"]["delivered"] == 400 - data["up"]["dropped"]
    assert 120 < data["up"]["dropped"] < 280
    assert len(down) == 400 == data["down"]["delivered"]
