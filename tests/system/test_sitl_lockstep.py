"""SITL flight tests in lockstep: sim-bridge and the companion as separate processes over real UDP.

paper-helix (ARCHITECTURE.md section 8) in lockstep at the scenario's control rate (100 Hz = the
physics step): the companion takes off, holds at the initial condition, flies the
30 s mission with t_m = 0 there, lands and disarms. Metrics over the last 10 s.
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.sitl

KEYS = ("att_rms_deg", "att_max_deg", "omega_rms", "pos_rms_m", "tau_mean", "tau_max")


def _fly(sitl_vehicle, sitl_companion, *args: str, timeout: float = 150.0) -> dict:
    vehicle = sitl_vehicle(scenario="paper-helix", lockstep=True)
    run = sitl_companion(vehicle, "fly", "--lockstep", "--scenario", "paper-helix", "--quiet", *args)
    code = run.wait(timeout)
    assert "Traceback" not in run.stderr()
    assert code == 0, run.stderr()[-3000:]
    rep = run.report()
    assert rep["ok"] and not rep["diverged"] and rep["lockstep"]
    assert rep["mission_flown_s"] == pytest.approx(30.0) and rep["mission_samples"] == 1000
    # lockstep: one control step per ODOMETRY tick, none missed, at control.rate
    assert rep["loop_hz"] == pytest.approx(100.0, rel=1e-9)
    assert rep["missed_deadlines"] == 0 and rep["jitter_p99_ms"] == 0.0
    phases = [p["phase"] for p in rep["phases"]]
    assert phases[-4:] == ["mission", "land", "disarm", "done"] and "takeoff" in phases
    return rep


def test_helix_motors_matches_offline_loop(sitl_vehicle, sitl_companion) -> None:
    """Same plant, same law, only the wire differs: steady state within 5 % of geopid/lab/offline.py."""
    from geopid.lab.offline import fly as offline_fly

    rep = _fly(sitl_vehicle, sitl_companion, "--mode", "motors")
    _, off = offline_fly("paper-helix")
    assert not off["diverged"]
    for k in KEYS:
        assert rep[k] == pytest.approx(off[k], rel=0.05), (k, rep[k], off[k])
    # measured: every metric agrees to about 1e-4 relative (float32 on the wire)
    assert rep["att_rms_deg"] == pytest.approx(off["att_rms_deg"], rel=1e-3)


def test_helix_attitude_mode_against_onboard_px4_controller(sitl_vehicle, sitl_companion) -> None:
    """SET_ATTITUDE_TARGET to the vehicle's PX4-style attitude/rate loops.

    Measured (2 runs, deterministic): att RMS 0.70 deg, max 0.75 deg, |omega| RMS
    0.038 rad/s, position RMS 13.4 mm. Bounds: about 1.4 x those.
    """
    rep = _fly(sitl_vehicle, sitl_companion, "--mode", "attitude")
    assert rep["tau_mean"] is None and rep["tau_max"] is None  # the torque is computed onboard
    assert rep["att_rms_deg"] < 1.0
    assert rep["att_max_deg"] < 1.05
    assert rep["omega_rms"] < 0.055
    assert rep["pos_rms_m"] < 0.019


def test_helix_rates_mode_against_onboard_rate_controller(sitl_vehicle, sitl_companion) -> None:
    """Body rates from the geometric attitude error to the vehicle's PX4-style rate loop.

    Measured: att RMS 0.30 deg, max 0.39 deg, |omega| RMS 0.016 rad/s, position RMS
    3.7 mm. Bounds: about 1.5 x those.
    """
    rep = _fly(sitl_vehicle, sitl_companion, "--mode", "rates")
    assert rep["att_rms_deg"] < 0.45
    assert rep["att_max_deg"] < 0.6
    assert rep["omega_rms"] < 0.025
    assert rep["pos_rms_m"] < 0.006
