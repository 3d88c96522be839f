"""Soak, CI size: about two minutes of simulated flight in lockstep (``scripts/soak.py`` runs the hour).

One vehicle and one ``companion run`` daemon for the whole run; figure-eights in
motors and attitude mode and a hover, each flight a take-off, the mission, a
landing and a disarm. Checked by ``soak.check``: no exception (both processes
alive, every flight ok, no traceback), RSS growth of each process under 5 % from
the end of the first flight to the end, ``max |R^T R - I|`` under 1e-10 over the
vehicle's whole ``--log``, finite state, one arm and one disarm per flight (log
transitions and STATUSTEXTs), no failsafe.

``test_back_to_back_flights_each_arm`` is the soak's first finding, kept as its own
test: a ``fly`` sent right after the previous flight ended must arm the vehicle
again (the daemon must not trust a heartbeat that still says "armed").
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from companion.daemon import ctl
from geopid.lab.link_faults import MavWatch, read_state_log
from geopid.lab.soak import check, run_soak

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(400)]


CI_PLAN = (
    ("figure-eight", "motors", 40.0),
    ("figure-eight", "attitude", 40.0),
    ("hover", "motors", 8.0),
)


def test_soak_two_minutes(sitl_instance: int, tmp_path: Path, record_property) -> None:
    res = run_soak(tmp_path / "soak", 120.0, CI_PLAN, instance=sitl_instance, wall_limit=240.0)
    problems = check(res)
    assert not problems, problems
    assert res.sim_s >= 120.0 and len(res.flights) >= 3
    for name, g in res.rss_growth.items():
        record_property(f"rss_growth_{name}", round(g, 5))
    record_property("orth_err_max", res.orth_err_max)
    record_property("flights", len(res.flights))
    print(
        f"\nsoak: {res.sim_s:.0f} s simulated in {res.wall_s:.0f} s wall, {len(res.flights)} flights, "
        f"RSS growth { ({k: f'{v * 100:.2f} %' for k, v in res.rss_growth.items()}) }, "
        f"max |R^T R - I| {res.orth_err_max:.2e}, {res.log_rows} log rows"
    )


def test_back_to_back_flights_each_arm(sitl_vehicle, sitl_companion, tmp_path: Path) -> None:
    log_path = tmp_path / "vehicle.csv"
    v = sitl_vehicle(scenario="figure-eight", lockstep=True, extra_args=["--log", str(log_path)])
    sock = tmp_path / "companion.sock"
    run = sitl_companion(v, "run", "--lockstep", "--control", str(sock), "--scenario", "figure-eight", "--quiet")

    def idle() -> bool:
        try:
            st = ctl(sock, ["status"], 2.0)
        except Exception:
            return False
        return st.get("state") == "idle" and bool(st.get("vehicle"))

    summaries = []
    with MavWatch(v.instance) as watch:
        for mode in ("motors", "attitude"):
            assert watch.wait(idle, 30.0, step=0.2), run.stderr()[-2000:]
            assert ctl(sock, ["fly", "hover", "--mode", mode, "--duration", "3"], 10.0).get("ok")
            summaries.append(ctl(sock, ["wait", "120"], 150.0)["summary"])
        time.sleep(1.0)
        armed_texts = len(watch.texts_matching("Armed by external command"))
    v.stop()
    log = read_state_log(log_path)
    arms = sum(1 for a, b in zip(log["armed"], log["armed"][1:]) if b and not a)
    assert all(s["ok"] for s in summaries), [s.get("error") for s in summaries]
    assert arms == 2 and armed_texts == 2, (
        f"2 flights but the vehicle armed {arms} time(s) ({armed_texts} 'Armed' STATUSTEXTs); second flight: "
        f"phases {[p['phase'] for p in summaries[1]['phases']]}, position error RMS {summaries[1]['pos_rms_m']:.2f} m"
    )
