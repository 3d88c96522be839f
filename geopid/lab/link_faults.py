"""Link-fault study: paper-helix flown through the UDP fault proxy, loss x latency, per output mode.

Each cell of the grid is one flight, in real time (the vehicle steps on the wall
clock, as PX4 SITL): a fresh ``sim-bridge --scenario paper-helix`` on a free
instance, the fault proxy (``scripts/udp_fault_proxy.py``) between it and the
companion, and ``companion fly --mode M --scenario paper-helix --duration D``
listening on a port of its own. The faults are symmetric: ``loss`` is the drop
probability of each direction, ``latency`` the one-way delay of each direction
(so the round trip is twice it). Take-off, settle, landing and disarming are flown
through the same faulty link; the metrics are the companion's (ARCHITECTURE.md section 8, over the
last ``metrics_window`` s of the mission).

Why real time and not lockstep: in lockstep the vehicle waits for each set-point,
so a delay on the wire costs wall time and nothing in simulated time -- a latency
study there measures nothing. (Lockstep + loss is a protocol test instead; see
``tests/geopid/lab/test_link_faults.py``.)

Usage::

    python scripts/link_fault_study.py --out out/link_faults            # full grid (about 20 min)
    python scripts/link_fault_study.py --out out/lf --modes attitude --loss 0 20 --latency 0 50 --duration 10

Writes ``OUT/link_faults.json`` (one record per flight) and ``OUT/link_faults.md``
(the table for ``docs/reliability.md``).

The module is also the harness the reliability tests and ``scripts/soak.py`` use:
:class:`MavWatch` (a GCS-side observer of a vehicle), :func:`start_companion`,
:func:`fly_through_proxy`, :func:`read_state_log`; and ``tests/sim_bridge/test_fuzz_vehicle.py``
its reader loop and poll (:func:`receive_messages`, :func:`wait_until`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M

from geopid.lab.fault_proxy import FaultProxy, LinkFaults
from geopid.mavlink.px4_modes import mode_name
from geopid.sitl.instances import allocate
from geopid.sitl.ports import ephemeral_udp_socket, free_udp_port
from geopid.sitl.processes import CompanionProcess, VehicleProcess, stop_process_group


def start_companion(args: Sequence[str], log_path: Path, env: dict[str, str] | None = None) -> CompanionProcess:
    """``companion ARGS...`` as a child in its own session (stdout+stderr to ``log_path``), started."""
    return CompanionProcess(args, env=env, log_path=log_path).start()


stop_process = stop_process_group  # the soak and the study stop their companions the same way


def kill9(p: CompanionProcess | subprocess.Popen[bytes]) -> None:
    """``kill -9`` the process itself (not its session)."""
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=5.0)


# -- receiving MAVLink on a plain UDP socket -------------------------------------------------------


def receive_messages(
    sock: socket.socket, rx: M.MAVLink, stop: threading.Event, on_messages: Callable[[list[Any]], None]
) -> None:
    """Reader thread body: each datagram on ``sock`` parsed by ``rx`` into ``on_messages(msgs)``, until ``stop``.

    ``sock`` needs a timeout (it is how ``stop`` is seen). Every datagram is parsed from a
    clean parser state, so a broken frame cannot swallow the next datagram's; one that
    makes pymavlink raise is dropped (a peer's bad bytes are a finding, not our crash).
    Socket errors (an ICMP port unreachable after the peer went away) are skipped.
    """
    while not stop.is_set():
        try:
            data, _ = sock.recvfrom(65535)
        except TimeoutError:
            continue
        except OSError:
            if stop.is_set():
                return
            continue
        rx.buf, rx.buf_index, rx.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception:
            continue
        on_messages(msgs)


def wait_until(pred: Callable[[], Any], timeout: float, step: float = 0.05) -> bool:
    """Poll ``pred`` every ``step`` s for up to ``timeout`` s (wall clock); whether it came true."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


# -- a GCS-side observer -------------------------------------------------------------------------


@dataclass
class ModeChange:
    wall: float
    sim_t: float
    mode: str
    armed: bool


@dataclass
class Text:
    wall: float
    sim_t: float
    severity: int
    text: str


class MavWatch:
    """Watches one vehicle on its GCS link (``18570+i``) as a ground station would.

    It heartbeats (as a GCS) to the vehicle every second, so the vehicle's GCS
    link answers it, and records: the vehicle's heartbeats (mode, armed), mode
    changes with the simulated time they were seen at, STATUSTEXTs (chunks
    joined), SYS_STATUS, and whether every ATTITUDE / LOCAL_POSITION_NED /
    GLOBAL_POSITION_INT was finite. Times: ``wall`` monotonic s, ``sim_t`` the
    vehicle's ``time_boot_ms`` (simulated) of the latest state message.

    Args:
        instance: the vehicle's SITL instance.
        port: the vehicle port to watch (default its GCS link).
    """

    def __init__(self, instance: int, port: int | None = None) -> None:
        self.sysid = instance + 1
        self.target = ("127.0.0.1", 18570 + instance if port is None else port)
        self.sock = ephemeral_udp_socket("127.0.0.1")
        self.sock.settimeout(0.05)
        self._mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self._rx = M.MAVLink(None)
        self._rx.robust_parsing = True
        self.lock = threading.Lock()
        self.heartbeats: list[tuple[float, int, int, int]] = []  # wall, base_mode, custom_mode, system_status
        self.changes: list[ModeChange] = []
        self.texts: list[Text] = []
        self._text_ids: dict[int, int] = {}
        self.nonfinite: list[str] = []
        self.state_msgs = 0
        self.sim_t = 0.0
        self.position: tuple[float, float, float] | None = None
        self.sys_status: Any = None
        self.landed_state = 0
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._read, daemon=True),
            threading.Thread(target=self._beat, daemon=True),
        ]
        for th in self._threads:
            th.start()

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self.sock.close()

    def __enter__(self) -> MavWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: M.MAVLink_message) -> None:
        try:
            self.sock.sendto(bytes(msg.pack(self._mav)), self.target)
        except OSError:
            pass

    def command(self, cmd: int, *params: float) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(self.sysid, 1, cmd, 0, *p))

    def _beat(self) -> None:
        while not self._stop.is_set():
            self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3))
            self._stop.wait(1.0)

    def _read(self) -> None:
        receive_messages(self.sock, self._rx, self._stop, self._on_datagram)

    def _on_datagram(self, msgs: list[Any]) -> None:
        with self.lock:
            for m in msgs:
                if m.get_srcSystem() == self.sysid and m.get_srcComponent() == 1:
                    self._on(m, time.monotonic())

    def _finite(self, name: str, vals: Sequence[float]) -> None:
        self.state_msgs += 1
        if not all(math.isfinite(float(v)) for v in vals):
            self.nonfinite.append(f"{name} {list(vals)}")

    def _on(self, m: Any, now: float) -> None:
        t = m.get_type()
        if t == "HEARTBEAT":
            armed = bool(m.base_mode & 128)
            self.heartbeats.append((now, m.base_mode, m.custom_mode, m.system_status))
            name = mode_name(m.custom_mode)
            if not self.changes or (self.changes[-1].mode, self.changes[-1].armed) != (name, armed):
                self.changes.append(ModeChange(now, self.sim_t, name, armed))
        elif t == "ATTITUDE":
            self.sim_t = m.time_boot_ms * 1e-3
            self._finite("ATTITUDE", (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed))
        elif t == "LOCAL_POSITION_NED":
            self.sim_t = m.time_boot_ms * 1e-3
            self.position = (m.x, m.y, m.z)
            self._finite("LOCAL_POSITION_NED", (m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif t == "GLOBAL_POSITION_INT":
            self.sim_t = m.time_boot_ms * 1e-3
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif t == "SYS_STATUS":
            self.sys_status = m
        elif t == "STATUSTEXT":
            text = (m.text.decode(errors="replace") if isinstance(m.text, bytes) else str(m.text)).rstrip("\x00")
            sid = getattr(m, "id", 0)
            if sid and sid in self._text_ids:
                i = self._text_ids[sid]
                old = self.texts[i]
                self.texts[i] = Text(old.wall, old.sim_t, old.severity, old.text + text)
            else:
                if sid:
                    self._text_ids[sid] = len(self.texts)
                self.texts.append(Text(now, self.sim_t, m.severity, text))

    # -- queries --------------------------------------------------------------------------------

    @property
    def mode(self) -> str | None:
        with self.lock:
            return self.changes[-1].mode if self.changes else None

    @property
    def armed(self) -> bool | None:
        with self.lock:
            return self.changes[-1].armed if self.changes else None

    def last_heartbeat_age(self) -> float:
        with self.lock:
            return time.monotonic() - self.heartbeats[-1][0] if self.heartbeats else math.inf

    def texts_matching(self, needle: str, since: float = -math.inf) -> list[Text]:
        with self.lock:
            return [t for t in self.texts if needle in t.text and t.wall >= since]

    def changes_since(self, wall: float) -> list[ModeChange]:
        with self.lock:
            return [c for c in self.changes if c.wall >= wall]

    def wait(self, pred: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
        return wait_until(pred, timeout, step)


# -- the vehicle's state log ----------------------------------------------------------------------


def read_state_log(path: Path) -> dict[str, list]:
    """The ``sim-bridge --log`` CSV as columns (floats where they parse)."""
    cols: dict[str, list] = {}
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        for name in header:
            cols[name] = []
        for row in reader:
            if len(row) != len(header):
                continue  # the last line of a log still being written
            for name, val in zip(header, row):
                try:
                    cols[name].append(float(val))
                except ValueError:
                    cols[name].append(val)
    return cols


# -- one flight through the proxy ------------------------------------------------------------------


@dataclass
class FlightSpec:
    """One flight of the study (module docstring)."""

    mode: str = "attitude"
    loss: float = 0.0  # per direction, 0..1
    latency_ms: float = 0.0  # one way, per direction
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    burst: float = 1.0
    duration: float = 20.0
    seed: int = 1
    lockstep: bool = False
    scenario: str = "paper-helix"
    companion_args: tuple[str, ...] = ()

    def faults(self) -> LinkFaults:
        return LinkFaults(
            loss=self.loss,
            burst=self.burst,
            latency_ms=self.latency_ms,
            jitter_ms=self.jitter_ms,
            duplicate=self.duplicate,
            reorder=self.reorder,
        )


def fly_through_proxy(
    spec: FlightSpec, workdir: Path, instance: int | None = None, timeout: float | None = None
) -> dict[str, Any]:
    """Fly ``spec`` (vehicle, proxy, companion as above); returns one result record.

    ``instance``: the SITL instance (the caller's lease); None: one leased here for the flight.
    """
    if instance is not None:
        return _fly_through_proxy(spec, workdir, int(instance), timeout)
    with allocate(160) as lease:
        return _fly_through_proxy(spec, workdir, lease.instance, timeout)


def _fly_through_proxy(spec: FlightSpec, workdir: Path, i: int, timeout: float | None) -> dict[str, Any]:
    workdir.mkdir(parents=True, exist_ok=True)
    tag = f"{spec.mode}-l{spec.loss:g}-d{spec.latency_ms:g}-{i}"
    cport = free_udp_port()
    proxy = FaultProxy(
        ("127.0.0.1", 14540 + i),
        ("127.0.0.1", cport),
        ("127.0.0.1", 14580 + i),
        up=spec.faults(),
        down=spec.faults(),
        seed=spec.seed,
    ).start()
    vehicle = VehicleProcess(i, scenario=spec.scenario, lockstep=spec.lockstep, log_path=workdir / f"{tag}.vehicle.log")
    report = workdir / f"{tag}.json"
    companion = None
    watch = None
    t0 = time.monotonic()
    record: dict[str, Any] = {**asdict(spec), "instance": i}
    try:
        vehicle.start()
        vehicle.wait_ready(20.0)
        watch = MavWatch(i)
        args = [
            "fly",
            "--url",
            f"udpin://127.0.0.1:{cport}",
            "--mode",
            spec.mode,
            "--scenario",
            spec.scenario,
            "--duration",
            f"{spec.duration:g}",
            "--report",
            str(report),
            "--quiet",
            *spec.companion_args,
        ]
        if spec.lockstep:
            args.append("--lockstep")
        companion = start_companion(args, workdir / f"{tag}.companion.log")
        limit = timeout if timeout is not None else 4.0 * spec.duration + 120.0
        try:
            code = companion.wait(timeout=limit)
        except subprocess.TimeoutExpired:
            code = None
        record["exit_code"] = code
        record["timed_out"] = code is None
        time.sleep(0.3)
        summary = json.loads(report.read_text()) if report.exists() else {}
        record.update(
            {
                k: summary.get(k)
                for k in (
                    "ok",
                    "error",
                    "att_rms_deg",
                    "att_max_deg",
                    "omega_rms",
                    "pos_rms_m",
                    "diverged",
                    "mission_flown_s",
                    "loop_hz",
                    "missed_deadlines",
                    "warnings",
                    "refusals",
                )
            }
        )
        record["failsafes"] = len(watch.texts_matching("Failsafe"))
        record["lockstep_timeouts"] = len(watch.texts_matching("Lockstep: no setpoint"))
        record["vehicle_nonfinite"] = len(watch.nonfinite)
        record["proxy"] = proxy.stats()
    finally:
        stop_process(companion)
        if watch is not None:
            watch.close()
        vehicle.stop()
        proxy.stop()
    record["wall_s"] = round(time.monotonic() - t0, 1)
    if companion is not None and record.get("ok") is None:
        log = (workdir / f"{tag}.companion.log").read_text(errors="replace").strip().splitlines()
        record["error"] = clean_error(log[-1]) if log else "no report"
        record["ok"] = False
    return record


# -- the grid ---------------------------------------------------------------------------------


def clean_error(text: str) -> str:
    """A companion log line without its ``companion [  1.23s] error:`` prefix."""
    return re.sub(r"^companion \[\s*[\d.]+s\]\s*(error:\s*)?", "", text or "")


def _fmt(x: Any, spec: str = ".2f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: one line per flight."""
    head = (
        "| mode | loss % | latency ms (one way) | result | att RMS deg | att max deg | pos RMS m | "
        "omega RMS rad/s | mission flown s | failsafes | datagrams dropped up/down | load |"
    )
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    for r in rows:
        p = r.get("proxy") or {}
        result = (
            "ok"
            if r.get("ok")
            else ("timeout" if r.get("timed_out") else f"FAILED: {clean_error(r.get('error') or '')[:60]}")
        )
        lines.append(
            f"| {r['mode']} | {r['loss'] * 100:g} | {r['latency_ms']:g} | {result} | {_fmt(r.get('att_rms_deg'))} | "
            f"{_fmt(r.get('att_max_deg'))} | {_fmt(r.get('pos_rms_m'), '.3f')} | {_fmt(r.get('omega_rms'))} | "
            f"{_fmt(r.get('mission_flown_s'), '.1f')} | {r.get('failsafes', '-')} | "
            f"{p.get('up', {}).get('dropped', 0)}/{p.get('down', {}).get('dropped', 0)} | "
            f"{r.get('load_before', '-')}/{r.get('load_after', '-')} |"
        )
    return "\n".join(lines) + "\n"


def wait_for_quiet_machine(max_load: float, max_wait: float, log: Callable[[str], None] = print) -> float:
    """Real-time flights are only as good as the CPU they get: wait (up to ``max_wait`` s) until the
    1-minute load average is below ``max_load``; returns the load average when we go."""
    deadline = time.monotonic() + max_wait
    said = False
    while os.getloadavg()[0] > max_load and time.monotonic() < deadline:
        if not said:
            log(f"  (load average {os.getloadavg()[0]:.1f} > {max_load:g}: waiting for a quieter machine)")
            said = True
        time.sleep(5.0)
    return os.getloadavg()[0]


def run_grid(
    modes: Sequence[str],
    losses: Sequence[float],
    latencies: Sequence[float],
    duration: float,
    out: Path,
    seed: int = 1,
    log: Callable[[str], None] = print,
    max_load: float = 1.5,
    max_wait: float = 300.0,
    retries: int = 1,
    companion_args: Sequence[str] = (),
    seeds: int = 1,
    resume: bool = False,
) -> list[dict[str, Any]]:
    """Fly the grid; a flight that failed while the machine was busy (load above ``max_load``) is flown
    again (``retries`` times) and the load averages are recorded with each flight. ``resume``: keep
    the flights already in ``out/link_faults.json`` and fly the rest."""
    rows: list[dict[str, Any]] = []
    out.mkdir(parents=True, exist_ok=True)
    if resume and (out / "link_faults.json").exists():
        rows = [r for r in json.loads((out / "link_faults.json").read_text()) if "exception" not in r]
    done = {(r["mode"], r["loss"], r["latency_ms"], r["seed"]) for r in rows}
    cells = [
        (m, lat, loss, sd) for m in modes for lat in latencies for loss in losses for sd in range(seed, seed + seeds)
    ]
    for mode, lat, loss, sd in cells:
        if (mode, loss, lat, sd) in done:
            continue
        spec = FlightSpec(
            mode=mode, loss=loss, latency_ms=lat, duration=duration, seed=sd, companion_args=tuple(companion_args)
        )
        for attempt in range(retries + 1):
            load0 = wait_for_quiet_machine(max_load, max_wait, log)
            try:
                rec = fly_through_proxy(spec, out / "runs")
            except (RuntimeError, OSError) as err:  # the vehicle did not start, a port was taken, ...
                rec = {**asdict(spec), "ok": False, "error": f"harness: {err}"[:300], "exception": True, "wall_s": 0.0}
            rec["load_before"], rec["load_after"] = round(load0, 2), round(os.getloadavg()[0], 2)
            rec["attempt"] = attempt + 1
            busy = max(rec["load_before"], rec["load_after"]) > max_load
            if rec.get("ok") or not busy:
                break
            log(f"  failed on a busy machine (load {rec['load_before']}/{rec['load_after']}): flying it again")
        rows.append(rec)
        log(
            f"{mode:9s} loss {loss * 100:4.0f}% latency {lat:4.0f} ms: "
            f"{'ok' if rec.get('ok') else 'FAILED ' + str(rec.get('error'))[:70]}, "
            f"att RMS {_fmt(rec.get('att_rms_deg'))} deg, pos RMS {_fmt(rec.get('pos_rms_m'), '.3f')} m, "
            f"{rec['wall_s']} s"
        )
        (out / "link_faults.json").write_text(json.dumps(rows, indent=1))
        (out / "link_faults.md").write_text(format_table(rows) + "\n" + format_summary(rows))
    return rows


def format_summary(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: per cell, flights completed and the median errors of those that did."""
    cells: dict[tuple[str, float, float], list[dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["mode"], r["loss"], r["latency_ms"]), []).append(r)
    lines = [
        "| mode | loss % | latency ms | completed | median att RMS deg | median pos RMS m | why the others failed |",
        "|---|---|---|---|---|---|---|",
    ]
    for (mode, loss, lat), rs in cells.items():
        ok = [r for r in rs if r.get("ok")]

        def med(k: str, ok: list[dict[str, Any]] = ok) -> Any:
            return sorted(r[k] for r in ok)[len(ok) // 2] if ok else None

        why = sorted({clean_error(r.get("error") or "?").split(":")[0][:50] for r in rs if not r.get("ok")})
        lines.append(
            f"| {mode} | {loss * 100:g} | {lat:g} | {len(ok)}/{len(rs)} | {_fmt(med('att_rms_deg'))} | "
            f"{_fmt(med('pos_rms_m'), '.3f')} | {'; '.join(why)} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--modes", nargs="+", default=["motors", "attitude"])
    p.add_argument("--loss", nargs="+", type=float, default=[0, 5, 10, 20], help="percent per direction")
    p.add_argument("--latency", nargs="+", type=float, default=[0, 10, 20, 50], help="ms one way")
    p.add_argument("--duration", type=float, default=20.0, help="mission length (s), default 20")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--seeds", type=int, default=1, help="fly each cell with this many seeds (seed, seed+1, ...)")
    p.add_argument("--resume", action="store_true", help="keep the flights already in OUT/link_faults.json")
    p.add_argument("--max-load", type=float, default=1.5, help="wait for a load average below this (default 1.5)")
    p.add_argument("--max-wait", type=float, default=300.0, help="longest wait for it (s)")
    p.add_argument(
        "--stale-timeout",
        type=float,
        default=None,
        help="companion --stale-timeout (default: the companion's, 0.2 s); the study uses 1.0 on a "
        "shared machine so that scheduling stalls do not end flights (docs/reliability.md)",
    )
    ns = p.parse_args(argv)
    extra = ("--stale-timeout", f"{ns.stale_timeout:g}") if ns.stale_timeout is not None else ()
    rows = run_grid(
        ns.modes,
        [x / 100.0 for x in ns.loss],
        ns.latency,
        ns.duration,
        ns.out,
        ns.seed,
        max_load=ns.max_load,
        max_wait=ns.max_wait,
        companion_args=extra,
        seeds=ns.seeds,
        resume=ns.resume,
    )
    print(format_table(rows))
    print(format_summary(rows))
    return 0 if all(r.get("ok") for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
