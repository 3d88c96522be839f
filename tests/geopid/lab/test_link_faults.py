"""Link faults between the companion and the vehicle, through the UDP fault proxy (CI-sized subset).

``scripts/link_fault_study.py`` flies the whole grid (paper-helix, motors and
attitude mode, loss 0/5/10/20 %, latency 0/10/20/50 ms, real time) and
``docs/reliability.md`` gives the table and the envelope. Here:

* the proxy is transparent: a lockstep flight through it with no faults has the
  very same summary as one without it (lockstep is deterministic);
* lockstep with datagram loss in both directions still completes with the error
  of a clean flight, and never falls back to the wall clock (the vehicle
  re-publishes the tick it waits on, the companion answers it again);
* inside the envelope, in real time, the flight completes within the stated error
  bounds: attitude mode at 5 % loss and 20 ms one-way latency and at 20 % and
  50 ms, motors mode at 5 % loss and no added latency, and attitude mode with
  jitter, duplication and reordering.

Real-time flights here are 12 s missions with the metrics over the last 5 s (the
study: 20 s missions, last 10 s), so that the initial-offset transient is over.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from geopid.lab.link_faults import FlightSpec, fly_through_proxy

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(300)]

# The envelope (docs/reliability.md): completes, with these steady-state bounds.
ENVELOPE = {
    # case: (mode, loss, one-way latency ms, att RMS deg, pos RMS m)
    "attitude": ("attitude", 0.05, 20.0, 5.0, 0.05),
    # the envelope's far corner since C6/C7 (the study: 4.2 deg, 0.037 m; bounds about 1.5x the
    # worst cell of the grid, 5.1 deg / 0.06 m at 50 ms)
    "attitude-20pct-50ms": ("attitude", 0.20, 50.0, 8.0, 0.1),
    # motors at 10 ms one way completed in the study (<= 2.6 deg RMS) but lost attitude once
    # in a loaded CI run (the PID's loop closes across the link): the tested envelope is 0 ms.
    "motors": ("motors", 0.05, 0.0, 3.0, 0.02),
}
# --stale-timeout 1.0 as in the study: a busy CI machine must not end a flight on a scheduling stall.
CI_ARGS = ("--set", "metrics_window=5", "--stale-timeout", "1.0")
STUDY_ARGS = ("--set", "metrics_window=10", "--stale-timeout", "1.0")  # scripts/link_fault_study.py's window


def _direct_lockstep(sitl_vehicle, sitl_companion, duration: float) -> dict:
    v = sitl_vehicle(scenario="paper-helix", lockstep=True)
    run = sitl_companion(v, "fly", "--lockstep", "--mode", "motors", "--duration", f"{duration:g}", "--quiet")
    assert run.wait(180) == 0, run.stderr()[-2000:]
    return run.report()


def test_proxy_is_transparent_in_lockstep(sitl_vehicle, sitl_companion, sitl_instance, tmp_path: Path) -> None:
    direct = _direct_lockstep(sitl_vehicle, sitl_companion, 5.0)
    rec = fly_through_proxy(FlightSpec(mode="motors", duration=5.0, lockstep=True), tmp_path, instance=sitl_instance)
    assert rec["ok"], rec
    assert rec["proxy"]["up"]["delivered"] == rec["proxy"]["up"]["received"] > 1000
    for k in ("att_rms_deg", "att_max_deg", "omega_rms", "pos_rms_m", "mission_flown_s"):
        assert rec[k] == direct[k], (k, rec[k], direct[k])


def test_lockstep_completes_with_loss_both_ways(sitl_instance, tmp_path: Path, record_property) -> None:
    clean = fly_through_proxy(
        FlightSpec(mode="motors", duration=3.0, lockstep=True), tmp_path / "clean", instance=sitl_instance
    )
    spec = FlightSpec(mode="motors", loss=0.01, duration=3.0, lockstep=True, seed=4)
    rec = fly_through_proxy(spec, tmp_path / "lossy", instance=sitl_instance, timeout=240.0)
    assert clean["ok"] and rec["ok"], rec
    assert rec["proxy"]["up"]["dropped"] > 0 and rec["proxy"]["down"]["dropped"] > 0
    # The lost packets changed the timing, not the control: the same error to within a few percent.
    assert rec["att_rms_deg"] <= 1.1 * clean["att_rms_deg"] + 0.2
    assert rec["pos_rms_m"] <= 1.1 * clean["pos_rms_m"] + 0.02
    assert rec["failsafes"] == 0
    # A lost set-point is answered again when the vehicle re-publishes the tick (0.2 s), before its
    # lockstep timeout (1 s) would let it run on the wall clock.
    assert rec["lockstep_timeouts"] == 0, rec["lockstep_timeouts"]
    record_property("lossy_wall_s", rec["wall_s"])
    record_property("clean_wall_s", clean["wall_s"])
    record_property("uplink_dropped", rec["proxy"]["up"]["dropped"])
    print(
        f"\nlockstep, 1 % loss: {rec['proxy']['up']['dropped']} set-points/commands and "
        f"{rec['proxy']['down']['dropped']} telemetry datagrams lost; wall {rec['wall_s']} s vs {clean['wall_s']} s clean"
    )


@pytest.mark.parametrize("case", sorted(ENVELOPE))
def test_realtime_flight_inside_the_envelope(case: str, sitl_instance, tmp_path: Path, record_property) -> None:
    mode, loss, latency, att_bound, pos_bound = ENVELOPE[case]
    # The far corner is flown as the study flies it (20 s mission, last 10 s): at 50 ms one way a
    # 12 s mission has not settled (a clean-clone run measured 0.117 m over its last 5 s).
    duration, args = (20.0, STUDY_ARGS) if latency >= 50.0 else (12.0, CI_ARGS)
    spec = FlightSpec(mode=mode, loss=loss, latency_ms=latency, duration=duration, seed=7, companion_args=args)
    rec = fly_through_proxy(spec, tmp_path, instance=sitl_instance)
    assert rec["ok"], json.dumps({k: rec.get(k) for k in ("error", "exit_code", "proxy")})
    assert rec["att_rms_deg"] <= att_bound and rec["pos_rms_m"] <= pos_bound, rec
    assert rec["failsafes"] == 0 and rec["vehicle_nonfinite"] == 0
    assert rec["proxy"]["up"]["dropped"] > 0
    record_property("att_rms_deg", round(rec["att_rms_deg"], 3))
    record_property("pos_rms_m", round(rec["pos_rms_m"], 4))
    print(
        f"\n{mode} at {loss * 100:g} % loss, {latency:g} ms: att RMS {rec['att_rms_deg']:.2f} deg, "
        f"pos RMS {rec['pos_rms_m']:.4f} m"
    )


def test_realtime_jitter_duplication_reordering(sitl_instance, tmp_path: Path) -> None:
    spec = FlightSpec(
        mode="attitude",
        latency_ms=5.0,
        jitter_ms=10.0,
        duplicate=0.02,
        reorder=0.02,
        duration=12.0,
        seed=9,
        companion_args=CI_ARGS,
    )
    rec = fly_through_proxy(spec, tmp_path, instance=sitl_instance)
    assert rec["ok"], rec
    att_bound, pos_bound = ENVELOPE["attitude"][3:]
    assert rec["att_rms_deg"] <= att_bound and rec["pos_rms_m"] <= pos_bound, rec
    print(f"\njitter/dup/reorder: att RMS {rec['att_rms_deg']:.2f} deg, pos RMS {rec['pos_rms_m']:.4f} m")
    p = rec["proxy"]
    assert p["up"]["duplicated"] > 0 and p["up"]["reordered"] > 0 and p["down"]["reordered"] > 0
