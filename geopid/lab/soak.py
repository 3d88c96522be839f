"""Soak: an hour of simulated flight in lockstep -- figure-eights, take-offs and landings, one vehicle, one daemon.

One ``sim-bridge --lockstep --scenario figure-eight --log`` and one ``companion run
--lockstep`` daemon live for the whole soak. Flights are started one after the
other with ``companion ctl fly`` (each: take off, settle, the mission, land,
disarm), cycling through a plan of figure-eights in motors and attitude mode and
short hovers, until the vehicle's simulated clock has passed the target.

Checked at the end (:func:`check`):

* no exception: both processes alive to the end, every flight ``ok``, no
  traceback in their output;
* memory: the resident set (psutil RSS) of each process grows less than 5 %
  from the end of the first flight (the warm-up) to the end;
* the rotation matrix stays orthogonal: ``max |R^T R - I|`` of the plant, from
  the vehicle's ``--log`` (column ``orth_err``), below 1e-10 over the whole soak;
  the state is finite throughout;
* events: as many arm and disarm transitions in the vehicle's log as flights
  (one take-off and one landing each), every flight reaching the mission and
  DONE, no failsafe, no NaN.

Usage::

    python scripts/soak.py --out out/soak                    # 1 hour of simulated flight
    python scripts/soak.py --out out/soak-short --sim-minutes 2

Writes ``OUT/soak.json`` (the numbers), ``OUT/vehicle.csv`` (the state log),
``OUT/*.log`` (the processes' output).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psutil

from companion.daemon import ctl
from geopid.lab.link_faults import MavWatch, start_companion, stop_process
from geopid.sitl.instances import InstanceLease, allocate
from geopid.sitl.processes import CompanionProcess, VehicleProcess

# (scenario, mode, mission seconds): cycled in this order.
DEFAULT_PLAN = (
    ("figure-eight", "motors", 60.0),
    ("figure-eight", "attitude", 60.0),
    ("hover", "motors", 10.0),
)
RSS_LIMIT = 0.05
ORTH_LIMIT = 1e-10


@dataclass
class SoakResult:
    sim_s: float = 0.0
    wall_s: float = 0.0
    flights: list[dict[str, Any]] = field(default_factory=list)
    rss: dict[str, list[tuple[float, int]]] = field(default_factory=dict)  # name -> [(sim t, bytes)]
    rss_growth: dict[str, float] = field(default_factory=dict)
    orth_err_max: float = math.nan
    log_rows: int = 0
    nonfinite_rows: int = 0
    arms: int = 0
    disarms: int = 0
    statustexts: dict[str, int] = field(default_factory=dict)
    alive: dict[str, bool] = field(default_factory=dict)
    tracebacks: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _rss(pid: int) -> int:
    """RSS (bytes) of a process and its children (the console script may be a wrapper)."""
    p = psutil.Process(pid)
    total = p.memory_info().rss
    for c in p.children(recursive=True):
        try:
            total += c.memory_info().rss
        except psutil.Error:
            pass
    return total


def scan_log(path: Path, result: SoakResult) -> None:
    """Stream the vehicle's CSV once: orthogonality, finiteness, arm/disarm transitions."""
    orth_max = 0.0
    rows = bad = arms = disarms = 0
    armed_prev = 0
    with open(path) as f:
        header = f.readline().strip().split(",")
        idx = {n: i for i, n in enumerate(header)}
        if "orth_err" not in idx:
            result.problems.append("the vehicle's --log has no orth_err column: cannot check orthogonality")
        num = [idx[n] for n in ("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r")]
        i_armed, i_orth = idx["armed"], idx.get("orth_err")
        for line in f:
            parts = line.rstrip("\n").split(",")
            if len(parts) != len(header):
                continue
            rows += 1
            if not all(math.isfinite(float(parts[i])) for i in num):
                bad += 1
            if i_orth is not None:
                orth_max = max(orth_max, float(parts[i_orth]))
            armed = int(parts[i_armed])
            if armed and not armed_prev:
                arms += 1
            elif armed_prev and not armed:
                disarms += 1
            armed_prev = armed
    result.orth_err_max = orth_max if i_orth is not None else math.nan
    result.log_rows, result.nonfinite_rows, result.arms, result.disarms = rows, bad, arms, disarms


def run_soak(
    out: Path,
    sim_seconds: float,
    plan: tuple[tuple[str, str, float], ...] = DEFAULT_PLAN,
    instance: int | None = None,
    wall_limit: float | None = None,
    log: Callable[[str], None] = print,
    settle_between: bool = True,
) -> SoakResult:
    """Fly the plan in a loop until ``sim_seconds`` of simulated time; returns the measurements.

    ``settle_between``: before the next ``fly``, wait until the daemon's status shows the vehicle
    disarmed (see the comment at the use).
    """
    out.mkdir(parents=True, exist_ok=True)
    lease: InstanceLease | None = None
    if instance is None:
        lease = allocate(200)  # held for the whole soak
        i = lease.instance
    else:
        i = int(instance)
    csv_path = out / "vehicle.csv"
    sock = out / "companion.sock"
    res = SoakResult()
    vehicle = VehicleProcess(
        i, scenario="figure-eight", lockstep=True, extra_args=["--log", str(csv_path)], log_path=out / "vehicle.log"
    )
    daemon: CompanionProcess | None = None
    t0 = time.monotonic()
    wall_limit = wall_limit if wall_limit is not None else 3.0 * sim_seconds + 300.0
    try:
        vehicle.start()
        vehicle.wait_ready(20.0)
        daemon = start_companion(
            [
                "run",
                "--lockstep",
                "--url",
                vehicle.url,
                "--control",
                str(sock),
                "--scenario",
                "figure-eight",
                "--quiet",
            ],
            out / "companion.log",
        )
        with MavWatch(i) as watch:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                try:
                    if ctl(sock, ["status"], 2.0).get("state") == "idle":
                        break
                except Exception:
                    pass
                time.sleep(0.2)
            else:
                raise RuntimeError("the companion daemon did not connect to the vehicle")
            k = 0
            while watch.sim_t < sim_seconds and time.monotonic() - t0 < wall_limit:
                scenario, mode, seconds = plan[k % len(plan)]
                answer = ctl(sock, ["fly", scenario, "--mode", mode, "--duration", f"{seconds:g}"], 10.0)
                if not answer.get("ok"):
                    res.problems.append(f"flight {k}: fly refused: {answer}")
                    break
                done = ctl(sock, ["wait", f"{max(600.0, 20 * seconds):g}"], max(650.0, 20 * seconds + 50))
                summary = (done or {}).get("summary") or {}
                phases = [p["phase"] for p in summary.get("phases", [])]
                res.flights.append(
                    {
                        "n": k,
                        "scenario": scenario,
                        "mode": mode,
                        "duration": seconds,
                        "ok": bool(summary.get("ok")),
                        "error": summary.get("error", ""),
                        "att_rms_deg": summary.get("att_rms_deg"),
                        "pos_rms_m": summary.get("pos_rms_m"),
                        "mission": "mission" in phases,
                        "done": phases[-1:] == ["done"],
                        "sim_t_end": watch.sim_t,
                    }
                )
                for name, pid in (("vehicle", vehicle.pid), ("companion", daemon.pid)):
                    res.rss.setdefault(name, []).append((watch.sim_t, _rss(pid)))
                log(
                    f"flight {k:3d} {scenario:12s} {mode:8s} {seconds:4.0f} s: "
                    f"{'ok' if summary.get('ok') else 'FAILED ' + str(summary.get('error'))}; sim {watch.sim_t:7.1f} s, "
                    f"wall {time.monotonic() - t0:6.1f} s, RSS vehicle {res.rss['vehicle'][-1][1] / 1e6:.1f} MB "
                    f"companion {res.rss['companion'][-1][1] / 1e6:.1f} MB"
                )
                if not summary.get("ok"):
                    res.problems.append(f"flight {k} failed: {summary.get('error')}")
                k += 1
                if settle_between:
                    # The daemon's view of the vehicle comes from its 1 Hz heartbeat (wall clock); in
                    # lockstep a flight ends seconds of simulated time before the next heartbeat says
                    # "disarmed". Wait for it, or the next flight skips arming (docs/reliability.md).
                    def disarmed() -> bool:
                        st = ctl(sock, ["status"], 5.0)
                        return bool(st.get("vehicle")) and st["vehicle"].get("armed") is False

                    if not watch.wait(disarmed, 10.0, step=0.1):
                        res.problems.append(f"after flight {k - 1}: the daemon still sees the vehicle armed")
            res.sim_s = watch.sim_t
            res.alive = {"vehicle": vehicle.alive, "companion": daemon.alive}
            kinds: dict[str, int] = {}
            for t in watch.texts:
                key = " ".join(t.text.split()[:3])
                kinds[key] = kinds.get(key, 0) + 1
            res.statustexts = kinds
            if watch.nonfinite:
                res.problems.append(f"non-finite telemetry: {watch.nonfinite[:2]}")
        try:
            ctl(sock, ["quit"], 5.0)
        except Exception:
            pass
    finally:
        stop_process(daemon)
        vehicle.stop()
        if lease is not None:
            lease.release()
    res.wall_s = time.monotonic() - t0
    for name in ("vehicle.log", "companion.log"):
        text = (out / name).read_text(errors="replace") if (out / name).exists() else ""
        if "Traceback" in text:
            res.tracebacks.append(name)
    scan_log(csv_path, res)
    for name, samples in res.rss.items():
        if len(samples) >= 2:
            res.rss_growth[name] = samples[-1][1] / samples[0][1] - 1.0
    (out / "soak.json").write_text(json.dumps(res.as_dict(), indent=1))
    return res


def check(res: SoakResult) -> list[str]:
    """What is wrong with a soak (module docstring); empty when all is well."""
    bad = list(res.problems)
    n = len(res.flights)
    if n == 0:
        bad.append("no flight")
    if not all(res.alive.values()):
        bad.append(f"a process died: {res.alive}")
    if res.tracebacks:
        bad.append(f"tracebacks in {res.tracebacks}")
    for f in res.flights:
        if not (f["ok"] and f["mission"] and f["done"]):
            bad.append(f"flight {f['n']}: {f}")
    for name, g in res.rss_growth.items():
        if g >= RSS_LIMIT:
            bad.append(f"{name} RSS grew {g * 100:.1f} % (limit {RSS_LIMIT * 100:g} %)")
    if not (res.orth_err_max < ORTH_LIMIT):
        bad.append(f"max |R^T R - I| = {res.orth_err_max:.3g} (limit {ORTH_LIMIT:g})")
    if res.nonfinite_rows:
        bad.append(f"{res.nonfinite_rows} non-finite rows in the vehicle's log")
    if res.arms != n or res.disarms != n:
        bad.append(f"{n} flights but {res.arms} arms and {res.disarms} disarms in the vehicle's log")
    texts = res.statustexts
    if texts.get("Armed by external", 0) != n or texts.get("Disarmed by external", 0) != n:
        bad.append(f"arm/disarm STATUSTEXTs do not match {n} flights: {texts}")
    if any(k.startswith("Failsafe") for k in texts):
        bad.append(f"failsafe during the soak: {texts}")
    return bad


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--sim-minutes", type=float, default=60.0, help="simulated flight time (default 60)")
    p.add_argument(
        "--back-to-back",
        action="store_true",
        help="start each flight as soon as the last one is done (no wait for the disarmed heartbeat)",
    )
    ns = p.parse_args(argv)
    res = run_soak(ns.out, ns.sim_minutes * 60.0, settle_between=not ns.back_to_back)
    problems = check(res)
    print(json.dumps({k: v for k, v in res.as_dict().items() if k not in ("flights", "rss")}, indent=1))
    print("PASS" if not problems else "FAIL:\n  " + "\n  ".join(problems))
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
