"""``sim-bridge --ulog DIR``: PX4 ULog flight logs, one per flight (sim_bridge/flight_log.py).

In process (fast): a simulated flight with its :class:`FlightLog` and the ``--log`` CSV writer side
by side; the log is read with pyulog and held against the CSV, the parameter table and the
STATUSTEXTs. As processes: a lockstep offboard flight over pymavlink (arm to auto-disarm after
landing), a ``kill -9`` mid-flight, bad directories at start, and the pytest plugin's
``--sitl-keep-logs``.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from pyulog import ULog

from geopid.ulog.writer import ULogWriter
from mixer.airframe import resolve_airframe
from sim_bridge.flight_log import TOPICS, FlightLog, check_log_directory
from sim_bridge.geo import GeoReference
from sim_bridge.modes import Mode
from sim_bridge.params import default_table
from sim_bridge.sim import PlantOptions, Simulation
from sim_bridge.simlog import StateLog
from tests.geopid.ulog.reading import read_quietly
from tests.helpers.vehicle import REPO, SimBridge, command, connect, env, reserve_instance, wait_for

pytestmark = pytest.mark.timeout(180)

TOPIC_NAMES = {t.name for t in TOPICS}
N_ROTORS = 4


# -- helpers --------------------------------------------------------------------------------------


def _sim(sysid: int = 1) -> Simulation:
    af = resolve_airframe("quad_x")
    return Simulation(af, default_table(af, sysid), PlantOptions())


def _steps(sim: Simulation, fl: FlightLog, n: int, csv_log: StateLog | None = None) -> None:
    """What the server does per physics step and per loop iteration, ``n`` times."""
    for _ in range(n):
        sim.step()
        if csv_log is not None:
            csv_log.write(sim)
        fl.step()
        for note in sim.vehicle.drain_notices():  # the endpoint's flush_notices, without links
            fl.statustext(int(note.severity), note.text)
        fl.poll()


def _logs(d: Path) -> list[Path]:
    return sorted(d.rglob("*.ulg"))


def _topic(ulog: ULog, name: str) -> dict[str, np.ndarray]:
    [data] = [d for d in ulog.data_list if d.name == name]
    return data.data


def _csv_rows(path: Path) -> dict[int, dict[str, str]]:
    with path.open() as f:
        return {int(r["t_us"]): r for r in csv.DictReader(f)}


def assert_log_matches_csv(ulog: ULog, rows: dict[int, dict[str, str]]) -> int:
    """Position, attitude and motors of the log equal the CSV rows of their timestamps to float32
    precision (the log's float fields are float32: exact equality after rounding the CSV's
    float64). Returns the number of samples compared."""
    n = 0
    checks = (
        ("vehicle_local_position", ("x", "y", "z"), ("x", "y", "z")),
        ("vehicle_attitude", ("q[0]", "q[1]", "q[2]", "q[3]"), ("qw", "qx", "qy", "qz")),
        ("actuator_motors", tuple(f"control[{i}]" for i in range(N_ROTORS)), tuple(f"u{i}" for i in range(N_ROTORS))),
    )
    for topic, fields, columns in checks:
        data = _topic(ulog, topic)
        stamps = data["timestamp"].tolist()
        assert stamps, topic
        for k, t in enumerate(stamps):
            row = rows[int(t)]  # every sample is at a physics step the CSV has
            for f, c in zip(fields, columns):
                assert data[f][k] == np.float32(float(row[c])), f"{topic}.{f} at t = {t} us"
            n += 1
    return n


# -- in process -----------------------------------------------------------------------------------


def test_one_flight_in_process_matches_the_csv_the_table_and_the_statustexts(tmp_path: Path) -> None:
    sim = _sim()
    fl = FlightLog(tmp_path / "ulog", sim, GeoReference(), 1)
    csv_path = tmp_path / "state.csv"
    state_log = StateLog(csv_path, sim.airframe.n_rotors)
    _steps(sim, fl, 25, state_log)
    assert _logs(tmp_path / "ulog") == []  # nothing before arming (SDLOG_MODE 0)
    params_at_arming = {n: sim.params[n] for n in sim.params.names}
    assert sim.vehicle.request_arm(sim.t, sim.state) == 0
    sim.vehicle.request_takeoff(sim.t, sim.state)
    _steps(sim, fl, 250 * 4, state_log)  # up to MIS_TAKEOFF_ALT
    sim.params.set("MPC_XY_P", 1.25)
    sim.vehicle.request_land(sim.t, sim.state)
    for _ in range(250 * 20):  # down, then COM_DISARM_LAND
        _steps(sim, fl, 25, state_log)
        if not sim.vehicle.armed:
            break
    assert not sim.vehicle.armed
    _steps(sim, fl, 25, state_log)
    state_log.close()
    [path] = _logs(tmp_path / "ulog")
    assert fl.paths == [path] and not fl.recording

    ulog = read_quietly(path)
    assert {d.name for d in ulog.data_list} == TOPIC_NAMES
    assert ulog.msg_info_dict["sys_name"] == "geopid-px4 sim_bridge"
    assert ulog.msg_info_dict["ver_hw"] == "SITL" and ulog.msg_info_dict["ver_sw"]
    assert ulog.msg_info_dict["time_ref_utc"] == 0 and ulog.msg_info_dict["sys_uuid"]
    assert ulog.initial_parameters.keys() == params_at_arming.keys()
    for name, value in params_at_arming.items():
        assert ulog.initial_parameters[name] == (value if isinstance(value, int) else np.float32(value)), name
    assert [(n, v) for _t, n, v in ulog.changed_parameters] == [("MPC_XY_P", 1.25)]
    texts = [(m.log_level_str(), m.message) for m in ulog.logged_messages]
    assert ("INFO", "Armed by external command") in texts
    assert ("INFO", "Disarmed by landing") in texts
    assert assert_log_matches_csv(ulog, _csv_rows(csv_path)) > 100
    status = _topic(ulog, "vehicle_status")
    assert status["arming_state"][0] == 2 and status["arming_state"][-1] == 1
    assert status["latest_disarming_reason"][-1] == 7  # AUTO_DISARM_LAND
    assert {17, 4, 18} <= set(status["nav_state"].tolist())  # takeoff, hold, land
    lpos = _topic(ulog, "vehicle_local_position")
    assert lpos["z"].min() < -2.0 and lpos["ref_lat"][0] == GeoReference().lat
    # 10 Hz (logged_topics.cpp: vehicle_local_position 100 ms) from the arming step on
    assert np.all(np.diff(lpos["timestamp"].astype(np.int64)) == 100_000)
    assert np.all(np.isnan(_topic(ulog, "actuator_motors")["control[4]"]))  # unused motors: NaN, as PX4


def _body_z(data: dict[str, np.ndarray], field: str) -> np.ndarray:
    """(n, 3) body z axes in world NED of the quaternions ``field[0..3]`` (w, x, y, z) of a topic."""
    w, x, y, z = (data[f"{field}[{i}]"].astype(float) for i in range(4))
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def test_position_control_logs_the_onboard_loops_set_points(tmp_path: Path) -> None:
    """Takeoff, hover, a 3 m reposition: the attitude, rate and torque set-points of the onboard
    cascade (the position loop's attitude, the attitude loop's rates, the rate loop's torque)."""
    sim = _sim()
    fl = FlightLog(tmp_path, sim, GeoReference(), 1)
    sim.vehicle.request_arm(sim.t, sim.state)
    sim.vehicle.request_takeoff(sim.t, sim.state)
    _steps(sim, fl, 250 * 6)  # up to MIS_TAKEOFF_ALT, then Hold
    assert sim.vehicle.mode is Mode.HOLD
    t_move = sim.t_us
    sim.vehicle.request_reposition(sim.t, sim.state, np.array([3.0, 0.0, math.nan]), math.nan, True)
    _steps(sim, fl, 250 * 4)
    fl.close()
    [path] = fl.paths
    ulog = read_quietly(path)
    att, att_sp = _topic(ulog, "vehicle_attitude"), _topic(ulog, "vehicle_attitude_setpoint")
    rates, torque = _topic(ulog, "vehicle_rates_setpoint"), _topic(ulog, "vehicle_torque_setpoint")
    thrust = _topic(ulog, "vehicle_thrust_setpoint")
    # The arming sample holds the disarmed step (no loop ran); every later one is finite.
    for data, fields in (
        (att_sp, ("roll_body", "pitch_body", "yaw_body", *(f"q_d[{i}]" for i in range(4)), "thrust_body[2]")),
        (rates, ("roll", "pitch", "yaw", "thrust_body[2]")),
        (torque, ("xyz[0]", "xyz[1]", "xyz[2]")),
    ):
        assert data["timestamp"].size > 100
        for f in fields:
            assert np.all(np.isfinite(data[f][1:])), f
    assert np.array_equal(rates["timestamp"], thrust["timestamp"])
    assert np.array_equal(rates["thrust_body[2]"][1:], thrust["xyz[2]"][1:])
    assert np.all(att_sp["thrust_body[2]"][1:] < -0.2)  # upwards, a hover's share of the thrust

    # Tilt: the angle between the desired and the actual thrust axis (body z).
    assert np.array_equal(att["timestamp"], att_sp["timestamp"])
    t = att["timestamp"].astype(np.int64)
    z, z_d = _body_z(att, "q"), _body_z(att_sp, "q_d")
    error = np.degrees(np.arccos(np.clip(np.sum(z * z_d, axis=1), -1.0, 1.0)))
    tilt_d = np.degrees(np.arccos(np.clip(z_d[:, 2], -1.0, 1.0)))
    hover = (t > t_move - 1_000_000) & (t <= t_move)
    assert hover.sum() == 20 and np.all(error[hover] < 1.0) and np.all(tilt_d[hover] < 1.0)  # steady hover
    move = t > t_move
    assert error[move][0] > 10.0  # the set-point steps first; the vehicle follows
    settled = t > t_move + 300_000
    assert tilt_d[settled].max() > 10.0 and np.all(error[settled] < 10.0)
    # The rate set-point turns the vehicle into the move (pitch down, north) and back; torque follows.
    assert rates["pitch"][rates["timestamp"] > t_move].min() < -0.5
    assert np.abs(torque["xyz[1]"][torque["timestamp"] > t_move]).max() > 0.01


def test_every_flight_is_its_own_file_and_a_close_ends_the_open_one(tmp_path: Path) -> None:
    sim = _sim()
    fl = FlightLog(tmp_path, sim, GeoReference(), 1)
    for _ in range(2):
        sim.vehicle.request_arm(sim.t, sim.state)
        _steps(sim, fl, 50)
        sim.vehicle.request_disarm(sim.t, sim.state)
        _steps(sim, fl, 5)
    sim.vehicle.request_arm(sim.t, sim.state)
    _steps(sim, fl, 50)
    fl.close()  # SIGINT/SIGTERM or the end of --duration while armed
    assert len(fl.paths) == 3 and _logs(tmp_path) == sorted(fl.paths)
    for p in fl.paths:
        assert read_quietly(p).data_list
    assert _topic(read_quietly(fl.paths[-1]), "vehicle_status")["arming_state"][-1] == 2


def test_an_unusable_directory_at_arming_is_a_warning_and_the_flight_goes_on(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    sim = _sim()
    fl = FlightLog(blocker, sim, GeoReference(), 1)  # gone bad after the start-up check
    assert sim.vehicle.request_arm(sim.t, sim.state) == 0
    notes = [n.text for n in sim.vehicle.drain_notices()]
    assert any(t.startswith("Logging not started") for t in notes), notes
    _steps(sim, fl, 50)
    assert sim.vehicle.armed and fl.paths == []


def test_a_full_disk_mid_flight_stops_the_logging_with_a_statustext(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sim = _sim()
    fl = FlightLog(tmp_path, sim, GeoReference(), 1)
    sim.vehicle.request_arm(sim.t, sim.state)
    sim.vehicle.request_takeoff(sim.t, sim.state)
    sim.vehicle.drain_notices()
    _steps(sim, fl, 50)
    time.sleep(0.3)  # the writer thread flushes every 50 ms: these samples reach the file

    def full(self: ULogWriter, data: bytes | bytearray) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ULogWriter, "_write_all", full)
    notes: list[str] = []
    deadline = time.monotonic() + 10.0
    while not notes and time.monotonic() < deadline:
        sim.step()
        fl.step()
        fl.poll()
        notes += [n.text for n in sim.vehicle.drain_notices() if n.text.startswith("Logging stopped")]
        time.sleep(0.001)
    assert notes and "No space left" in notes[0]
    assert sim.vehicle.armed and sim.vehicle.mode is Mode.TAKEOFF  # the flight goes on
    _steps(sim, fl, 50)
    fl.close()
    ulog = ULog(str(fl.paths[0]))  # what was written before the failure still reads
    assert _topic(ulog, "vehicle_attitude")["timestamp"].size > 0


def test_check_log_directory(tmp_path: Path) -> None:
    made = check_log_directory(tmp_path / "new" / "logs")
    assert made.is_dir() and list(made.iterdir()) == []  # the probe file is gone
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="not a directory"):
        check_log_directory(tmp_path / "file")
    with pytest.raises(ValueError, match="cannot write"):
        check_log_directory(tmp_path / "file" / "sub")


# -- the vehicle process ----------------------------------------------------------------------------


def run_cli(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*command(), *args], cwd=REPO, env=env(), capture_output=True, text=True, timeout=timeout)


def _unwritable_directory(tmp_path: Path) -> Path:
    """A directory where no file can be created: read-only for an ordinary user; root writes
    anywhere it has permission bits, so for root sysfs (no regular files can be made there)."""
    if os.geteuid() == 0:
        return Path("/sys")
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    return d


@pytest.mark.parametrize("kind", ["file", "unwritable"])
def test_a_bad_ulog_directory_is_one_line_and_exit_2(kind: str, tmp_path: Path) -> None:
    if kind == "file":
        bad = tmp_path / "not-a-dir"
        bad.write_text("")
    else:
        bad = _unwritable_directory(tmp_path)
    with reserve_instance() as i:
        r = run_cli("--instance", str(i), "--ulog", str(bad))
    assert r.returncode == 2, r.stderr
    errors = [line for line in r.stderr.splitlines() if "error:" in line]  # after argparse's usage lines
    assert len(errors) == 1 and "--ulog" in errors[0] and str(bad) in errors[0], r.stderr
    assert "Traceback" not in r.stderr and "sim-bridge instance" not in r.stdout


POSITION_ONLY = 0b110111111000  # SET_POSITION_TARGET_LOCAL_NED type_mask: position and yaw


class LockstepPilot:
    """Drives a ``--lockstep`` vehicle from pymavlink: one stamped position set-point per ODOMETRY
    (docs/ARCHITECTURE.md section 5), commands in between; keeps what the vehicle says."""

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self.t_us = -1
        self.acks: dict[int, int] = {}
        self.texts: list[str] = []
        self.armed = False

    def ticks(self, n: int, target: tuple[float, float, float] = (0.0, 0.0, -1.5)) -> None:
        m = self.mav
        done = 0
        deadline = time.monotonic() + 60.0
        while done < n:
            assert time.monotonic() < deadline, f"lockstep stalled at t = {self.t_us} us"
            msg = m.recv_match(type=["ODOMETRY", "COMMAND_ACK", "STATUSTEXT", "HEARTBEAT"], blocking=True, timeout=2)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "COMMAND_ACK":
                self.acks[msg.command] = msg.result
            elif kind == "STATUSTEXT":
                self.texts.append(msg.text)
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "ODOMETRY" and msg.time_usec > self.t_us:
                self.t_us = msg.time_usec
                x, y, z = target
                m.mav.set_position_target_local_ned_send(
                    self.t_us // 1000,
                    m.target_system,
                    1,
                    mavlink2.MAV_FRAME_LOCAL_NED,
                    POSITION_ONLY,
                    x,
                    y,
                    z,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0.0,
                    0.0,
                )
                done += 1

    def command(self, cmd: int, *params: float) -> None:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.mav.mav.command_long_send(self.mav.target_system, 1, cmd, 0, *p)


def test_a_lockstep_offboard_flight_is_one_log_equal_to_the_csv(tmp_path: Path) -> None:
    ulog_dir, csv_path = tmp_path / "ulog", tmp_path / "state.csv"
    with reserve_instance() as i:
        sb = SimBridge("--instance", str(i), "--lockstep", "--ulog", str(ulog_dir), "--log", str(csv_path))
        try:
            mav = connect(i)
            assert mav.wait_heartbeat(timeout=10) is not None
            pilot = LockstepPilot(mav)
            pilot.ticks(60)  # a set-point stream before Offboard (PX4's "above 2 Hz")
            pilot.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6)  # custom, main mode OFFBOARD
            pilot.ticks(5)
            pilot.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            pilot.ticks(500)  # 2 s: up to 1.5 m
            assert pilot.acks.get(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink2.MAV_RESULT_ACCEPTED
            pilot.command(mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan)
            for _ in range(40):  # down at MPC_LAND_SPEED, then COM_DISARM_LAND (2 s)
                pilot.ticks(50)
                if any("Disarmed" in t for t in pilot.texts):
                    break
            assert any("Disarmed by landing" in t for t in pilot.texts), pilot.texts
            pilot.ticks(10)
            mav.close()
        finally:
            assert sb.stop() == 0, sb.stderr
    assert "Traceback" not in sb.stderr
    [path] = _logs(ulog_dir)
    assert path.parent.name.count("-") == 2 and len(path.stem) >= 8  # YYYY-MM-DD/HH_MM_SS.ulg
    ulog = read_quietly(path)
    assert {d.name for d in ulog.data_list} == TOPIC_NAMES
    af = resolve_airframe("quad_x")
    table = default_table(af, i + 1)
    assert ulog.initial_parameters == {
        n: (v if isinstance(v, int) else float(np.float32(v))) for n, v in ((n, table[n]) for n in table.names)
    }
    texts = [(m.log_level_str(), m.message) for m in ulog.logged_messages]
    assert ("INFO", "Armed by external command") in texts and ("INFO", "Disarmed by landing") in texts
    assert assert_log_matches_csv(ulog, _csv_rows(csv_path)) > 50
    sp = _topic(ulog, "trajectory_setpoint")
    assert np.any(sp["position[2]"] == np.float32(-1.5))  # the offboard set-point
    # Offboard position set-points are flown by the onboard cascade: its loops' set-points are
    # logged over the 2 s climb and the descent (NaN only while no loop runs: landed, disarmed).
    for name, field, at_least in (
        ("vehicle_attitude_setpoint", "q_d[0]", 30),  # 20 Hz
        ("vehicle_rates_setpoint", "pitch", 75),  # 50 Hz
        ("vehicle_torque_setpoint", "xyz[1]", 75),
    ):
        assert np.isfinite(_topic(ulog, name)[field]).sum() >= at_least, name


def test_kill_9_mid_flight_leaves_a_log_that_reads_to_its_last_flushed_block(tmp_path: Path) -> None:
    ulog_dir = tmp_path / "ulog"
    with reserve_instance() as i:
        sb = SimBridge("--instance", str(i), "--ulog", str(ulog_dir))
        try:
            mav = connect(i)
            assert mav.wait_heartbeat(timeout=10) is not None
            mav.arducopter_arm()
            ack = wait_for(mav, "COMMAND_ACK", lambda a: a.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 5.0)
            assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
            mav.mav.command_long_send(
                mav.target_system,
                1,
                mavlink2.MAV_CMD_NAV_TAKEOFF,
                0,
                math.nan,
                0,
                0,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
            )
            assert wait_for(mav, "LOCAL_POSITION_NED", lambda p: p.z < -0.5, 10.0) is not None
            time.sleep(1.5)  # more than the fsync interval (1 s)
            mav.close()
        finally:
            assert sb.stop(signal.SIGKILL) == -signal.SIGKILL
    [path] = _logs(ulog_dir)
    ulog = ULog(str(path))
    z = _topic(ulog, "vehicle_local_position")["z"]
    assert z.size > 10 and z.min() < -0.5  # in the air when it was killed
    assert ulog.initial_parameters and "Armed by external command" in [m.message for m in ulog.logged_messages]


# -- the pytest plugin ------------------------------------------------------------------------------

PLUGIN_TESTS = """
    import time
    from pymavlink import mavutil


    def fly(sitl_vehicle):
        v = sitl_vehicle()
        m = mavutil.mavlink_connection(v.url.replace("udpin://", "udpin:"), source_system=255, dialect="common")
        assert m.wait_heartbeat(timeout=10) is not None
        m.arducopter_arm()
        assert m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5) is not None
        time.sleep(0.5)
        m.close()


    def test_fails(sitl_vehicle):
        fly(sitl_vehicle)
        assert False, "this test fails on purpose"


    def test_passes(sitl_vehicle):
        fly(sitl_vehicle)
"""


def test_the_plugin_keeps_the_logs_of_failed_tests_only(tmp_path: Path) -> None:
    (tmp_path / "test_flights.py").write_text(textwrap.dedent(PLUGIN_TESTS))
    keep = tmp_path / "kept"
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "test_flights.py"]
        + ["--basetemp", str(tmp_path / "inner"), "--sitl-keep-logs", str(keep)],
        cwd=tmp_path,
        env=env(),
        capture_output=True,
        text=True,
        timeout=150,
    )
    assert r.returncode == 1 and "1 failed, 1 passed" in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]
    [folder] = keep.iterdir()
    assert "test_fails" in folder.name
    [log] = _logs(folder)
    assert read_quietly(log).data_list
    assert "SITL flight logs of failed tests" in r.stdout and str(folder) in r.stdout
    assert "ULog flight logs kept in" in r.stdout  # the failed test's own report section
    assert _logs(tmp_path / "inner") == []  # the passed test's log was deleted, the failed one's moved
