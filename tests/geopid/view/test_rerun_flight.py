"""A real flight in the flight view: the companion and the bundled vehicle as two processes.

``companion demo --lockstep`` (lockstep: deterministic and immune to the machine's
load; the claims here are about what is recorded, not about real time) flies
paper-helix in motors mode for a 5 s mission and saves both halves of one
recording: ``flight.rrd`` (the companion: references, errors, torque, F_I, motor
commands, saturation, its events) and ``flight.vehicle.rrd`` (the vehicle: ground
truth pose, rates, velocity, rotor states, its STATUSTEXTs). They are read back
with ``rerun.chunk.RrdReader`` and checked entity by entity against the flight's
own report (control steps, mission samples, phases), verified with ``rerun rrd
verify``, and shown in the headless native viewer (the screenshot is kept as
``artifacts/flightview/real_flight.png``).

Also: ``companion fly`` against a vehicle that records nothing (as with a real
PX4) puts the received state into the view itself, and a vehicle that dies
mid-flight leaves the companion's failsafe in the event log.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from geopid.view import entities as E
from geopid.view.blueprint import EVENTS_VIEW_NAME, PLOT_VIEWS, VIEW_3D_NAME
from tests.helpers.rerun import (
    blueprint_views,
    check_screenshot,
    colour_mask,
    column,
    events,
    read_rrd,
    rrd_verify,
    wait_for_text,
)

pytestmark = pytest.mark.sitl

ROOT = Path(__file__).resolve().parents[3]
ARTIFACTS = ROOT / "artifacts" / "flightview"
COMPANION = Path(sys.executable).parent / "companion"
POSE_HZ = 30.0  # FlightRecorder's default pose rate
DT = 0.01  # paper-helix: control.rate 100 Hz = the physics step
VEHICLE_DT = 0.02  # sim-bridge records its ground truth at 50 Hz (RERUN_RATE_HZ)
MISSION_S = 5.0
RECORDING_ID = "rerun-flight-test"

CONTROL_SERIES = (
    E.PLOT_ATT_ERR,
    E.PLOT_OMEGA_ERR,
    E.PLOT_POS_ERR,
    E.PLOT_TAU,
    E.PLOT_TAU_NORM,
    E.PLOT_F_I,
    E.PLOT_THRUST,
    E.PLOT_MOTOR_CMD,
    E.PLOT_SATURATED,
)
VEHICLE_SERIES = (E.PLOT_BODY_RATE, E.PLOT_VELOCITY, E.PLOT_MOTOR_ACTUAL)


# --- reading recordings back (the shared readers are in tests.helpers.rerun) ---------------------------


def pose_bins(t: np.ndarray) -> int:
    """How many poses the recorder keeps of samples at times ``t``: one per 1/30 s bin."""
    return len(np.unique(np.floor(np.asarray(t) * POSE_HZ + 1e-9)))


# --- the flight ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flight(tmp_path_factory, _sitl_pool) -> dict:
    out = tmp_path_factory.mktemp("rerun_flight")
    instance = _sitl_pool.take()
    try:
        r = subprocess.run(
            [
                str(COMPANION),
                "demo",
                "--lockstep",
                "--duration",
                str(MISSION_S),
                "--instance",
                str(instance),
                "--rerun",
                "save",
                str(out / "flight.rrd"),
                "--recording-id",
                RECORDING_ID,
                "--report",
                str(out / "report.json"),
                "--vehicle-log",
                str(out / "vehicle.log"),
            ],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=out,
        )
    finally:
        _sitl_pool.give_back(instance)
    assert r.returncode == 0, r.stderr[-4000:] + (out / "vehicle.log").read_text(errors="replace")[-2000:]
    rep = json.loads((out / "report.json").read_text())
    files = (out / "flight.rrd", out / "flight.vehicle.rrd")
    return {"run": r, "report": rep, "files": files, "companion": read_rrd(files[0]), "vehicle": read_rrd(files[1])}


def test_the_flight_flew_and_says_where_its_recording_is(flight):
    r, rep = flight["run"], flight["report"]
    assert "Traceback" not in r.stderr
    assert rep["ok"] and rep["mode"] == "motors" and rep["mission_samples"] == int(MISSION_S / DT)
    files = [str(p) for p in flight["files"]]
    rec = rep["recording"]
    assert rec["id"] == RECORDING_ID and rec["files"] == files and rec["dropped"] == 0
    assert rec["open"] == f"rerun {files[0]} {files[1]}"
    # the printed table says it too
    assert re.search(rf"open it with +rerun {re.escape(files[0])} {re.escape(files[1])}\n", r.stdout), r.stdout
    for f in files:
        assert re.search(rf"saved to +{re.escape(f)}\n", r.stdout), r.stdout


def test_both_files_are_one_recording_with_the_blueprint(flight):
    for role in ("companion", "vehicle"):
        d = flight[role]
        (rec,) = d["recordings"]
        assert (rec.application_id, rec.recording_id) == ("geopid", RECORDING_ID), role
        assert len(d["blueprints"]) == 1
        views = blueprint_views(d["reader"])
        assert views[VIEW_3D_NAME] == ("3D", "world")
        assert views[EVENTS_VIEW_NAME] == ("TextLog", "events")
        assert {n: v for n, v in views.items() if v[0] == "TimeSeries"} == {n: ("TimeSeries", o) for n, o in PLOT_VIEWS}
        assert {"/" + E.WORLD, "/" + E.GROUND} <= d["static"]  # NED view coordinates and the ground grid
    res = rrd_verify(*flight["files"])
    assert res.returncode == 0, res.stdout + res.stderr
    assert "2 files verified without error" in res.stdout + res.stderr


def test_companion_entities_rows_and_times(flight):
    rep, d = flight["report"], flight["companion"]
    phases = {p["phase"]: p["t"] for p in rep["phases"]}
    steps = rep["control_steps"]
    # one ControlSample per control step: every step from the takeoff to the landing
    t = d["times"]["/" + E.PLOT_ATT_ERR]
    assert len(t) == steps > 0
    assert t[0] == pytest.approx(phases["takeoff"], abs=1e-9)
    assert phases["disarm"] - DT - 1e-9 <= t[-1] <= phases["disarm"] + 1e-9
    np.testing.assert_allclose(np.diff(t), DT, atol=1e-6)  # lockstep: every tick, none lost
    # the mission is in there whole: 500 samples from t_m = 0
    t0 = rep["mission_start_t"]
    assert int(np.sum((t >= t0 - 1e-9) & (t < t0 + MISSION_S - 1e-9))) == rep["mission_samples"] == 500
    for ent in CONTROL_SERIES:  # F_I and the motor commands too: motors mode
        np.testing.assert_array_equal(d["times"]["/" + ent], t, err_msg=ent)
        assert "/" + ent in d["static"]  # series names and colours
    _, cmds = column(d, E.PLOT_MOTOR_CMD, "Scalars:scalars")
    assert {len(c) for c in cmds} == {4} and all(0.0 <= u <= 1.0 for c in cmds for u in c)
    _, f_i = column(d, E.PLOT_F_I, "Scalars:scalars")
    assert np.max(np.abs(np.array(f_i))) > 0.0  # the integrator moved (the disturbance)
    # the ghost and the thrust arrow: one pose per 1/30 s bin of those samples; the path in segments
    for ent in (E.DESIRED, E.VEHICLE_THRUST):
        assert d["rows"]["/" + ent] == pose_bins(t), ent
        assert d["times"]["/" + ent][0] == t[0]
    assert d["rows"]["/" + E.PATH_DESIRED] >= 5
    assert {"/" + E.DESIRED_FRAME, "/" + E.DESIRED_ROTORS} <= d["static"]
    # the bundled vehicle draws itself: the companion does not duplicate it
    assert not any(k in d["rows"] for k in ("/" + E.VEHICLE, "/" + E.PATH_FLOWN, *("/" + s for s in VEHICLE_SERIES)))


def test_vehicle_entities_rows_and_times(flight):
    dv, dc = flight["vehicle"], flight["companion"]
    t = dv["times"]["/" + E.PLOT_BODY_RATE]
    # every 2nd physics step (50 Hz) from the first step on, none dropped, past the companion's end
    assert t[0] == pytest.approx(VEHICLE_DT, abs=1e-9)
    np.testing.assert_allclose(np.diff(t), VEHICLE_DT, atol=1e-6)
    assert t[-1] >= dc["times"]["/" + E.PLOT_ATT_ERR][-1]
    for ent in VEHICLE_SERIES:
        np.testing.assert_array_equal(dv["times"]["/" + ent], t, err_msg=ent)
    for ent in (E.VEHICLE, E.VEHICLE_MOTORS):
        assert dv["rows"]["/" + ent] == pose_bins(t), ent
    assert dv["rows"]["/" + E.PATH_FLOWN] >= 5
    assert {"/" + E.VEHICLE_FRAME, "/" + E.VEHICLE_ROTORS} <= dv["static"]
    # the pose is the flight: on the ground at the start and the end, up to the helix between
    _, trans = column(dv, E.VEHICLE, "Transform3D:translation")
    z = np.array([tr[0][2] for tr in trans])
    assert abs(z[0]) < 0.05 and abs(z[-1]) < 0.05 and z.min() < -2.5
    assert not any(k in dv["rows"] for k in ("/" + E.DESIRED, *("/" + s for s in CONTROL_SERIES)))


def test_events_armed_mode_changes_and_phases(flight):
    rep = flight["report"]
    ev_c = events(flight["companion"], "companion")
    texts = [x for _, _, x in ev_c]
    ts = [t for t, _, _ in ev_c]
    assert ts == sorted(ts)
    assert texts[0].startswith("heartbeat: AUTO.LOITER, disarmed")  # what the vehicle was in at the start
    for expected in (
        "phase prestream",
        "phase offboard",
        "heartbeat: mode OFFBOARD",
        "vehicle in OFFBOARD",
        "phase arm",
        "vehicle armed",
        "heartbeat: armed",
        "phase takeoff",
        "phase settle",
        "phase mission",
        "phase land",
        "landed",
        "phase disarm",
        "vehicle disarmed",
        "phase done",
    ):
        assert expected in texts, (expected, texts)
    order = [texts.index(x) for x in ("phase offboard", "vehicle armed", "phase mission", "phase land", "phase done")]
    assert order == sorted(order)
    assert ev_c[texts.index("phase mission")][0] == pytest.approx(rep["mission_start_t"], abs=1e-9)
    assert {lv for _, lv, _ in ev_c} == {"INFO"}  # a clean flight: no warnings
    # the vehicle logs its own messages (once: the companion does not echo them here)
    ev_v = events(flight["vehicle"], "vehicle")
    # its mode changes (PX4 wording) and every STATUSTEXT it sent, in order
    assert [x for _, _, x in ev_v] == ["mode Offboard", "Armed by external command", "Disarmed by external command"]
    assert not any(x.startswith("vehicle: ") for x in texts)
    # One clock for both: the companion learns of the arming (its ACK) after the vehicle
    # armed, a few ticks later at most; how many depends on the machine's load, since
    # in lockstep a command is handled at the tick in which it arrives.
    armed_t = ev_c[texts.index("vehicle armed")][0]
    offboard_v, armed_v = ev_v[0][0], ev_v[1][0]
    assert offboard_v <= armed_v <= armed_t + 1e-9
    assert armed_t - armed_v < 0.1


def test_headless_viewer_shows_the_real_flight(flight):
    """The native viewer (headless, lavapipe) opens both files as one flight: no view
    reports a problem, and the picture shows the vehicle, the ghost and both paths."""
    from geopid.view.screenshot import HeadlessViewer

    rep = flight["report"]
    png = ARTIFACTS / "real_flight.png"
    with HeadlessViewer() as viewer:
        viewer.open(flight["files"])
        # 0.5 s into the mission the vehicle is still about 0.8 m from the reference that
        # jumped to b_d(0): the ghost (desired pose) apart from the body. For a look only.
        early = viewer.screenshot(ARTIFACTS / "real_flight_ghost.png", time_s=rep["mission_start_t"] + 0.5)
        assert early.view_problems == []
        # in the air, 4 s into the helix
        res = viewer.screenshot(
            png, time_s=rep["mission_start_t"] + 4.0, view_shots=[VIEW_3D_NAME], hide_side_panels=False
        )  # already hidden by the first shot (a toggle)
    assert len(res.store_ids) == 1 and res.store_ids[0].endswith(f":{RECORDING_ID}")  # one flight of both files
    t_end = max(t[-1] for role in ("companion", "vehicle") for t in flight[role]["times"].values())
    assert res.timeline_range_s[0] == pytest.approx(0.0, abs=1e-9)  # the first event
    assert res.timeline_range_s[1] == pytest.approx(t_end, abs=1e-9)  # the whole flight of both processes
    view3d = check_screenshot(res, png)
    w = view3d.shape[1]

    def pixels(rgb: tuple[int, ...]) -> np.ndarray:
        return colour_mask(view3d, rgb)

    ys, xs = np.nonzero(pixels(E.C_DESIRED))  # the desired path: takeoff and 0.4 turn of the helix
    assert len(xs) > 150 and xs.max() - xs.min() > 0.1 * w, len(xs)
    assert pixels(E.C_FRAME).sum() > 150  # the vehicle's arms and its flown path (orange)
    assert pixels(E.C_CCW).sum() > 20 and pixels(E.C_CW).sum() > 20  # its rotor discs
    assert pixels(E.C_THRUST).sum() > 10  # the thrust arrow


# --- without a vehicle recorder (a real PX4), and a failsafe ------------------------------------------


def test_fly_records_the_received_state_when_the_vehicle_records_nothing(sitl_vehicle, sitl_companion, tmp_path):
    """Against a vehicle that records nothing (real PX4), ``companion fly --rerun``
    records the state it receives as the vehicle (the body has a pose) and the
    vehicle's STATUSTEXTs as events. In attitude mode (what flies a real PX4) the
    torque is computed onboard: no F_I, no motor commands, the torque plot is empty
    (NaN), the thrust is there."""
    vehicle = sitl_vehicle(scenario="paper-helix", lockstep=True)
    rrd = tmp_path / "fly.rrd"
    run = sitl_companion(
        vehicle,
        "fly",
        "--lockstep",
        "--mode",
        "attitude",
        "--duration",
        "2",
        "--rerun",
        "save",
        str(rrd),
        "--recording-id",
        "fly-alone",
    )
    assert run.wait(240) == 0, run.stderr()[-3000:]
    rep = run.report()
    d = read_rrd(rrd)
    # one VehicleSample per ODOMETRY tick (100 Hz in lockstep), from t = 0 to the last one flown
    t = d["times"]["/" + E.PLOT_BODY_RATE]
    assert t[0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(np.diff(t), DT, atol=1e-6)
    np.testing.assert_array_equal(d["times"]["/" + E.PLOT_VELOCITY], t)
    tc = d["times"]["/" + E.PLOT_ATT_ERR]
    assert len(tc) == rep["control_steps"] and tc[-1] <= t[-1]
    assert d["rows"]["/" + E.VEHICLE] == pose_bins(t)
    assert d["rows"]["/" + E.PATH_FLOWN] >= 2
    assert {"/" + E.VEHICLE_FRAME, "/" + E.VEHICLE_ROTORS} <= d["static"]
    _, trans = column(d, E.VEHICLE, "Transform3D:translation")
    assert min(tr[0][2] for tr in trans) < -1.5  # it took off to the helix (NED: up is -z)
    for ent in (E.PLOT_THRUST, E.PLOT_TAU, E.PLOT_TAU_NORM, E.PLOT_POS_ERR, E.DESIRED):
        assert "/" + ent in d["rows"], ent
    assert "/" + E.PLOT_F_I not in d["rows"] and "/" + E.PLOT_MOTOR_CMD not in d["rows"]
    _, tau = column(d, E.PLOT_TAU_NORM, "Scalars:scalars")
    assert all(math.isnan(v[0]) for v in tau)
    _, thrust = column(d, E.PLOT_THRUST, "Scalars:scalars")
    assert max(v[0] for v in thrust) > 40.0  # about the weight, 42.6 N, in flight
    texts = [x for _, _, x in events(d, "companion")]
    assert "vehicle: Armed by external command" in texts  # (the disarm's may come after the flight ended)
    assert rrd_verify(rrd).returncode == 0


def test_a_vehicle_lost_mid_flight_is_an_error_event(sitl_vehicle, sitl_companion, tmp_path):
    """The vehicle dies in the mission: the companion's stale-state failsafe ends the
    flight (exit 3), the event log says so at ERROR, and the file is still valid."""
    vehicle = sitl_vehicle(scenario="paper-helix", lockstep=True)
    rrd = tmp_path / "lost.rrd"
    run = sitl_companion(vehicle, "fly", "--lockstep", "--duration", "30", "--rerun", "save", str(rrd))
    wait_for_text(run.log_path, "phase mission", run.proc)
    vehicle.kill()
    assert run.wait(120) == 3, run.stderr()[-3000:]
    assert "Traceback" not in run.stderr()
    ev = events(read_rrd(rrd), "companion")
    t_fail, level, text = ev[-1]
    assert level == "ERROR" and text.startswith("flight failed: stale state: no vehicle state"), ev[-3:]
    assert rrd_verify(rrd).returncode == 0
    assert math.isfinite(t_fail)
