"""A UDP fault-injection proxy between two MAVLink peers (loopback), importable and as a CLI.

It sits between the companion (the *client* side) and the vehicle (the *server*
side) and forwards every datagram, after applying the faults configured for its
direction: ``up`` is client -> server (set-points, commands), ``down`` is
server -> client (telemetry, heartbeats, ACKs).

Wiring for PX4 SITL instance ``i`` (the vehicle sends to ``14540+i`` from
``14580+i``; the companion listens on a port ``P`` of its own)::

    vehicle 14580+i  <->  [server side: bound 14540+i]  proxy  [client side: ephemeral]  <->  companion udpin P

Each side keeps the peer it last heard from (like PX4's UDP link and pymavlink's
``udpin``), starting from the default peer given; so the vehicle's answers go
back to the proxy, and the companion's go to the proxy's client socket.

Faults per direction (:class:`LinkFaults`), all seeded (:class:`random.Random`
per direction, so a given packet sequence always sees the same faults):

* ``loss``: probability a datagram is dropped. With ``burst`` > 1 the losses come
  in bursts (Gilbert model: the long-run loss rate is still ``loss``, the mean
  length of a run of losses is ``burst``); ``burst`` <= 1 is independent loss.
* ``latency_ms``: fixed one-way delay; ``jitter_ms``: an extra uniform delay in
  ``[0, jitter_ms]``. Jitter alone keeps the order (a FIFO link whose delay
  varies: a datagram never overtakes the one before it), as most real links do.
* ``reorder``: probability a datagram is held back ``reorder_ms`` more, so the
  ones after it overtake it (explicit reordering).
* ``duplicate``: probability a datagram is delivered twice.
* ``corrupt``: probability one random bit of the datagram is flipped.
* ``blackhole``: every datagram is dropped (a cut link); :meth:`FaultProxy.cut`
  cuts a direction for a while at run time.

Faults can be changed at run time (:meth:`FaultProxy.set_faults`, thread-safe).
Counters per direction (:class:`DirectionStats`) say what was done.

CLI::

    python scripts/udp_fault_proxy.py --server-bind 127.0.0.1:14540 --server-peer 127.0.0.1:14580 \\
        --client-peer 127.0.0.1:24540 --loss 0.1 --latency 20 --seed 1

prints one line with the client-side port, then runs until SIGINT/SIGTERM or
``--duration``, then prints the counters as JSON.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import random
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass
from typing import Any

from geopid.sitl.ports import ephemeral_udp_socket
from sim_bridge.udp import Address, receive_datagrams, send_datagram

UP = "up"  # client -> server
DOWN = "down"  # server -> client
DIRECTIONS = (UP, DOWN)


@dataclass(frozen=True)
class LinkFaults:
    """Faults of one direction (module docstring). Probabilities in [0, 1], times in ms."""

    loss: float = 0.0
    burst: float = 1.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    reorder: float = 0.0
    reorder_ms: float = 20.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    blackhole: bool = False

    def __post_init__(self) -> None:
        for name in ("loss", "reorder", "duplicate", "corrupt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name}: a probability in [0, 1], got {v!r}")
        for name in ("latency_ms", "jitter_ms", "reorder_ms"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: a finite number of ms >= 0, got {v!r}")
        if not (isinstance(self.burst, (int, float)) and math.isfinite(self.burst) and self.burst > 0.0):
            raise ValueError(f"burst: mean loss-burst length > 0 (<= 1: independent loss), got {self.burst!r}")
        if self.burst > 1.0 and self.loss >= 1.0:
            raise ValueError("burst > 1 needs loss < 1")

    @property
    def is_clean(self) -> bool:
        """No fault at all: datagrams are forwarded at once."""
        return (
            self.loss == 0.0
            and self.latency_ms == 0.0
            and self.jitter_ms == 0.0
            and self.reorder == 0.0
            and self.duplicate == 0.0
            and self.corrupt == 0.0
            and not self.blackhole
        )


@dataclass
class DirectionStats:
    """What one direction did with its datagrams."""

    received: int = 0
    delivered: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    cut: int = 0
    send_errors: int = 0
    max_queue: int = 0
    delay_sum_ms: float = 0.0

    @property
    def mean_delay_ms(self) -> float:
        return self.delay_sum_ms / self.delivered if self.delivered else 0.0

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["mean_delay_ms"] = round(self.mean_delay_ms, 3)
        d.pop("delay_sum_ms")
        return d


class _Direction:
    """Fault decisions of one direction (the only place random numbers are drawn)."""

    def __init__(self, faults: LinkFaults, seed: int) -> None:
        self.faults = faults
        self.rng = random.Random(seed)
        self.stats = DirectionStats()
        self.bad_state = False  # Gilbert model: in a loss burst
        self.last_due = 0.0
        self.cut_until = -math.inf

    def lose(self) -> bool:
        f = self.faults
        if f.loss <= 0.0:
            return False
        if f.burst <= 1.0:
            return self.rng.random() < f.loss
        # Gilbert: bad -> good with 1/burst; good -> bad with p such that the bad share is `loss`.
        p_gb = f.loss / (f.burst * (1.0 - f.loss))
        if self.bad_state:
            if self.rng.random() < 1.0 / f.burst:
                self.bad_state = False
        elif self.rng.random() < p_gb:
            self.bad_state = True
        return self.bad_state

    def plan(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        """(due time, bytes) to deliver for one received datagram (empty when dropped)."""
        f = self.faults
        st = self.stats
        st.received += 1
        if f.blackhole or now < self.cut_until:
            st.cut += 1
            return []
        if self.lose():
            st.dropped += 1
            return []
        if f.corrupt > 0.0 and data and self.rng.random() < f.corrupt:
            bit = self.rng.randrange(len(data) * 8)
            b = bytearray(data)
            b[bit // 8] ^= 1 << (bit % 8)
            data = bytes(b)
            st.corrupted += 1
        delay = f.latency_ms
        if f.jitter_ms > 0.0:
            delay += self.rng.uniform(0.0, f.jitter_ms)
        due = now + delay * 1e-3
        if f.reorder > 0.0 and self.rng.random() < f.reorder:
            due += f.reorder_ms * 1e-3  # held back; does not move the FIFO horizon
            st.reordered += 1
        else:
            due = max(due, self.last_due)
            self.last_due = due
        out = [(due, data)]
        if f.duplicate > 0.0 and self.rng.random() < f.duplicate:
            out.append((due, data))
            st.duplicated += 1
        return out


def parse_address(text: str) -> Address:
    """``HOST:PORT`` (HOST optional: 127.0.0.1) to an address tuple."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"expected HOST:PORT, got {text!r}") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"port out of range in {text!r}")
    return (host or "127.0.0.1", p)


class FaultProxy:
    """The proxy (module docstring). Runs in its own thread: :meth:`start`, :meth:`stop`.

    Args:
        server_bind: address the server (vehicle) sends to, e.g. ``("127.0.0.1", 14540 + i)``.
        client_peer: where the client (companion) listens, e.g. ``("127.0.0.1", P)``.
        server_peer: the server's address before it speaks (``("127.0.0.1", 14580 + i)``), or None.
        client_bind: local address of the client-side socket (default: a kernel-chosen port on
            127.0.0.1 that is no SITL instance's port, :func:`geopid.sitl.ports.ephemeral_udp_socket`).
        up, down: faults of each direction.
        seed: seed of the fault decisions (each direction gets its own stream).
        learn_peers: follow the address each side last heard from (default True).

    Raises:
        OSError: a bind fails.
    """

    def __init__(
        self,
        server_bind: Address,
        client_peer: Address,
        server_peer: Address | None = None,
        client_bind: Address = ("127.0.0.1", 0),
        up: LinkFaults | None = None,
        down: LinkFaults | None = None,
        seed: int = 0,
        learn_peers: bool = True,
    ) -> None:
        self._server_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._server_sock.bind(server_bind)
            if client_bind[1] == 0:
                self._client_sock = ephemeral_udp_socket(client_bind[0])
            else:
                self._client_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    self._client_sock.bind(client_bind)
                except OSError:
                    self._client_sock.close()
                    raise
        except OSError:
            self._server_sock.close()
            raise
        for s in (self._server_sock, self._client_sock):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.server_local: Address = self._server_sock.getsockname()
        self.client_local: Address = self._client_sock.getsockname()
        self.client_peer: Address | None = client_peer
        self.server_peer: Address | None = server_peer
        self.learn_peers = learn_peers
        self.seed = int(seed)
        self._dirs = {
            UP: _Direction(up or LinkFaults(), self.seed * 2 + 1),
            DOWN: _Direction(down or LinkFaults(), self.seed * 2 + 2),
        }
        self._lock = threading.Lock()
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_at: float | None = None
        self.error: BaseException | None = None

    # -- control ---------------------------------------------------------------------------

    def start(self) -> FaultProxy:
        self._thread = threading.Thread(target=self._run_guarded, name="udp-fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        for s in (self._server_sock, self._client_sock):
            try:
                s.close()
            except OSError:
                pass

    def __enter__(self) -> FaultProxy:
        return self.start() if self._thread is None else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def set_faults(self, up: LinkFaults | None = None, down: LinkFaults | None = None) -> None:
        """Change the faults of one or both directions (from any thread)."""
        with self._lock:
            if up is not None:
                self._dirs[UP].faults = up
            if down is not None:
                self._dirs[DOWN].faults = down

    def faults(self, direction: str) -> LinkFaults:
        return self._dirs[direction].faults

    def cut(self, seconds: float, directions: tuple[str, ...] = DIRECTIONS) -> None:
        """Drop everything in ``directions`` for the next ``seconds`` (a link outage)."""
        until = time.monotonic() + float(seconds)
        with self._lock:
            for d in directions:
                self._dirs[d].cut_until = until

    def stats(self) -> dict[str, dict[str, Any]]:
        """Counters of both directions (a snapshot)."""
        with self._lock:
            return {d: self._dirs[d].stats.as_dict() for d in DIRECTIONS}

    def describe(self) -> str:
        return (
            f"udp-fault-proxy: server side {self.server_local[0]}:{self.server_local[1]} "
            f"(peer {self.server_peer}), client side {self.client_local[0]}:{self.client_local[1]} "
            f"(peer {self.client_peer}); up {self._dirs[UP].faults}, down {self._dirs[DOWN].faults}"
        )

    # -- the loop --------------------------------------------------------------------------------

    def _run_guarded(self) -> None:
        try:
            self.run()
        except BaseException as err:
            self.error = err

    def run(self) -> None:
        """Forward until :meth:`stop` (the thread's body; the CLI calls it directly)."""
        self.started_at = time.monotonic()
        socks = [self._server_sock, self._client_sock]
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = 0.05
            if self._heap:
                timeout = max(0.0, min(timeout, self._heap[0][0] - now))
            try:
                readable, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                raise
            for s in readable:
                self._drain(s)
            self._deliver_due(time.monotonic())

    def _drain(self, sock: socket.socket) -> None:
        direction = DOWN if sock is self._server_sock else UP
        for data, addr in receive_datagrams(sock, 512):
            if (
                self.learn_peers
                or (direction == DOWN and self.server_peer is None)
                or (direction == UP and self.client_peer is None)
            ):
                if direction == DOWN:
                    self.server_peer = addr
                else:
                    self.client_peer = addr
            now = time.monotonic()
            with self._lock:
                d = self._dirs[direction]
                clean = d.faults.is_clean and now >= d.cut_until and not self._heap
                if clean:
                    d.stats.received += 1
                    plan = [(now, data)]
                else:
                    plan = d.plan(data, now)
            for due, payload in plan:
                if due <= now and not self._heap:
                    self._send(direction, payload, 0.0)
                else:
                    self._seq += 1
                    heapq.heappush(self._heap, (due, self._seq, direction, payload))
            if len(self._heap) > self._dirs[direction].stats.max_queue:
                self._dirs[direction].stats.max_queue = len(self._heap)

    def _deliver_due(self, now: float) -> None:
        heap = self._heap
        while heap and heap[0][0] <= now:
            due, seq, direction, payload = heapq.heappop(heap)
            self._send(direction, payload, max(0.0, now - due))

    def _send(self, direction: str, payload: bytes, late_s: float) -> None:
        d = self._dirs[direction]
        if direction == DOWN:
            sock, peer = self._client_sock, self.client_peer
        else:
            sock, peer = self._server_sock, self.server_peer
        if peer is None:
            d.stats.send_errors += 1
            return
        if send_datagram(sock, payload, peer) is None:
            d.stats.delivered += 1
            d.stats.delay_sum_ms += d.faults.latency_ms + late_s * 1e3
        else:
            d.stats.send_errors += 1


# -- CLI -----------------------------------------------------------------------------------------


def _faults_from_args(ns: argparse.Namespace, prefix: str) -> LinkFaults:
    def pick(name: str) -> Any:
        v = getattr(ns, f"{prefix}_{name}")
        return getattr(ns, name) if v is None else v

    return LinkFaults(
        loss=pick("loss"),
        burst=pick("burst"),
        latency_ms=pick("latency"),
        jitter_ms=pick("jitter"),
        reorder=pick("reorder"),
        reorder_ms=pick("reorder_ms"),
        duplicate=pick("duplicate"),
        corrupt=pick("corrupt"),
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="udp_fault_proxy.py",
        description="UDP fault-injection proxy between a MAVLink client (companion) and server (vehicle).",
        epilog="Per-direction options (--up-loss, --down-latency, ...) override the symmetric ones.",
    )
    p.add_argument("--server-bind", type=parse_address, help="where the vehicle sends (e.g. 127.0.0.1:14540)")
    p.add_argument("--server-peer", type=parse_address, default=None, help="the vehicle before it speaks (14580+i)")
    p.add_argument("--client-bind", type=parse_address, default=("127.0.0.1", 0), help="client-side socket")
    p.add_argument("--client-peer", type=parse_address, help="where the companion listens (udpin port)")
    p.add_argument(
        "--instance",
        type=int,
        default=None,
        help="SITL instance: sets --server-bind 127.0.0.1:14540+N and --server-peer 127.0.0.1:14580+N",
    )
    for name, kind, default, what in (
        ("loss", float, 0.0, "drop probability"),
        ("burst", float, 1.0, "mean loss-burst length"),
        ("latency", float, 0.0, "one-way delay (ms)"),
        ("jitter", float, 0.0, "extra uniform delay 0..J (ms)"),
        ("reorder", float, 0.0, "probability of holding a datagram back"),
        ("reorder-ms", float, 20.0, "how long a reordered datagram is held (ms)"),
        ("duplicate", float, 0.0, "duplication probability"),
        ("corrupt", float, 0.0, "bit-flip probability"),
    ):
        dest = name.replace("-", "_")
        p.add_argument(f"--{name}", dest=dest, type=kind, default=default, help=f"{what} (both directions)")
        for pre in ("up", "down"):
            p.add_argument(f"--{pre}-{name}", dest=f"{pre}_{dest}", type=kind, default=None, help=argparse.SUPPRESS)
    p.add_argument("--seed", type=int, default=0, help="seed of the fault decisions (default 0)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--stats", default=None, metavar="PATH", help="write the counters as JSON here at exit")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    if ns.instance is not None:
        ns.server_bind = ns.server_bind or ("127.0.0.1", 14540 + ns.instance)
        ns.server_peer = ns.server_peer or ("127.0.0.1", 14580 + ns.instance)
    if ns.server_bind is None or ns.client_peer is None:
        parser.error("need --server-bind (or --instance) and --client-peer")
    try:
        up, down = _faults_from_args(ns, "up"), _faults_from_args(ns, "down")
    except ValueError as err:
        parser.error(str(err))
    try:
        proxy = FaultProxy(ns.server_bind, ns.client_peer, ns.server_peer, ns.client_bind, up, down, ns.seed)
    except OSError as err:
        print(f"udp_fault_proxy: cannot bind: {err}", file=sys.stderr)
        return 1
    print(proxy.describe(), flush=True)
    print(f"client-port {proxy.client_local[1]}", flush=True)

    def on_signal(signum: int, frame: Any) -> None:
        proxy._stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if ns.duration is not None:
        timer = threading.Timer(ns.duration, proxy._stop.set)
        timer.daemon = True
        timer.start()
    try:
        proxy.run()
    finally:
        stats = proxy.stats()
        proxy.stop()
        text = json.dumps(stats)
        print(text, flush=True)
        if ns.stats:
            with open(ns.stats, "w") as f:
                f.write(text + "\n")
    return 0


__all__ = ["DIRECTIONS", "DOWN", "UP", "DirectionStats", "FaultProxy", "LinkFaults", "parse_address"]

if __name__ == "__main__":
    sys.exit(main())
