"""The ``sim-bridge`` command: options, errors, signals, scenarios, several instances side by side."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from tests.helpers.vehicle import REPO, SimBridge, command, connect, drain, env, reserve_instance, wait_for

pytestmark = pytest.mark.timeout(120)


def run_cli(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*command(), *args], cwd=REPO, env=env(), capture_output=True, text=True, timeout=timeout)


def test_python_dash_m_runs_the_same_command() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "sim_bridge", "--help"], cwd=REPO, env=env(), capture_output=True, text=True, timeout=30
    )
    assert r.returncode == 0 and "--lockstep" in r.stdout and "14580+N" in r.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--physics-rate", "-5"], "--physics-rate"),
        (["--speed", "nan"], "--speed"),
        (["--instance", "400"], "--instance"),
        (["--no-such-option"], "unrecognized arguments"),
        (["--set", 'plant.integrator="lgvi"'], "--set needs --scenario"),
        (["--scenario", "no-such-scenario"], "--scenario"),
        (["--scenario", "paper-helix", "--set", 'plant.integrater="lgvi"'], "integrater"),
        (["--airframe", "/nonexistent/frame.toml"], "--airframe"),
        (["--lockstep", "--realtime"], "not allowed with"),
        (["--home", "47.3,8.5"], "--home"),
        (["--rerun", "bogus-sink"], "sink"),
    ],
)
def test_wrong_options_exit_2_with_a_message(args: list[str], needle: str) -> None:
    if "--instance" in args:
        r = run_cli(*args)
    else:
        with reserve_instance() as i:  # should a bad value slip through, the vehicle binds leased ports
            r = run_cli("--instance", str(i), *args)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr


def test_busy_port_is_a_clear_error() -> None:
    with reserve_instance() as i:
        blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        blocker.bind(("127.0.0.1", 14580 + i))
        try:
            r = run_cli("--instance", str(i))
        finally:
            blocker.close()
    assert r.returncode == 1 and "cannot bind" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_stop_cleanly(sig: int, tmp_path: Path) -> None:
    log = tmp_path / "state.csv"
    with reserve_instance() as i:
        sb = SimBridge("--instance", str(i), "--log", str(log))
        assert sb.stop(sig) == 0
    assert "Traceback" not in sb.stderr and "KeyboardInterrupt" not in sb.stderr
    assert log.read_text().startswith("t_us,x,y,z,")


def test_scenario_sets_the_plant_and_duration_ends_the_run(tmp_path: Path) -> None:
    log = tmp_path / "helix.csv"
    with reserve_instance() as i:
        r = run_cli(
            "--instance",
            str(i),
            "--scenario",
            "paper-helix",
            "--set",
            'plant.integrator="lgvi"',
            "--speed",
            "10",
            "--duration",
            "1.0",
            "--log",
            str(log),
        )
    assert r.returncode == 0, r.stderr
    assert "physics 100 Hz" in r.stdout  # paper-helix: h = 0.01 s
    rows = log.read_text().splitlines()
    assert len(rows) - 1 == 100 and rows[-1].startswith("1000000,")


def test_two_instances_side_by_side() -> None:
    with reserve_instance() as a, reserve_instance() as b:
        ma, mb = connect(a), connect(b)
        try:
            with SimBridge("--instance", str(a)) as sa, SimBridge("--instance", str(b)) as sbb:
                assert f"udp 127.0.0.1:{14580 + a}" in sa.banner and f"udp 127.0.0.1:{18570 + b}" in sbb.banner
                ha = wait_for(ma, "HEARTBEAT", lambda h: h.get_srcComponent() == 1)
                hb = wait_for(mb, "HEARTBEAT", lambda h: h.get_srcComponent() == 1)
                assert ha.get_srcSystem() == a + 1 and hb.get_srcSystem() == b + 1
                # Arming one leaves the other alone.
                drain(ma)
                drain(mb)
                ma.mav.command_long_send(a + 1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                assert wait_for(ma, "COMMAND_ACK", lambda k: k.command == 400).result == 0
                assert wait_for(ma, "HEARTBEAT", lambda h: h.get_srcComponent() == 1 and h.base_mode & 128)
                hb2 = wait_for(mb, "HEARTBEAT", lambda h: h.get_srcComponent() == 1, 2.5)
                assert hb2.get_srcSystem() == b + 1 and not hb2.base_mode & 128
                # A command for the other system is not acted on (nor acknowledged).
                mb.mav.command_long_send(a + 1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
                assert wait_for(mb, "COMMAND_ACK", timeout=1.0) is None
                assert wait_for(ma, "HEARTBEAT", lambda h: h.get_srcComponent() == 1).base_mode & 128
        finally:
            ma.close()
            mb.close()
        assert sa.returncode == 0 and sbb.returncode == 0


def test_gcs_link_answers_the_client_that_spoke(tmp_path: Path) -> None:
    """GCS link 18570+i: a client elsewhere than 14550 speaks first and is answered there."""
    with reserve_instance() as i, SimBridge("--instance", str(i)) as sb:
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{18570 + i}", source_system=255, dialect="common")
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
            gcs.mav.param_request_read_send(i + 1, 1, b"MAV_SYS_ID", -1)
            pv = wait_for(gcs, "PARAM_VALUE", lambda p: p.param_id == "MAV_SYS_ID", 3.0)
            assert pv is not None
            hb = wait_for(gcs, "HEARTBEAT", lambda h: h.get_srcComponent() == 1, 3.0)
            assert hb is not None and hb.get_srcSystem() == i + 1
        finally:
            gcs.close()
    assert sb.returncode == 0


def test_bind_address_is_used_only_when_asked() -> None:
    with reserve_instance() as i, SimBridge("--instance", str(i), "--bind", "0.0.0.0") as sb:
        assert f"udp 0.0.0.0:{14580 + i} -> 127.0.0.1:{14540 + i}" in sb.banner
        m = connect(i)
        try:
            assert wait_for(m, "HEARTBEAT", lambda h: h.get_srcComponent() == 1, 3.0) is not None
        finally:
            m.close()
    with reserve_instance() as i, SimBridge("--instance", str(i)) as sb:
        assert f"udp 127.0.0.1:{14580 + i} -> 127.0.0.1:{14540 + i}" in sb.banner


def test_rerun_recording_of_the_ground_truth(tmp_path: Path) -> None:
    rrd = tmp_path / "vehicle.rrd"
    with reserve_instance() as i:
        r = run_cli(
            "--instance",
            str(i),
            "--duration",
            "1.0",
            "--speed",
            "5",
            "--rerun",
            f"save:{rrd}",
            "--recording-id",
            "sim-bridge-test",
        )
    assert r.returncode == 0, r.stderr
    from rerun.chunk import RrdReader

    summary = str(RrdReader(str(rrd)).stream().collect().summary())
    assert "timelines=['sim_time']" in summary


@pytest.mark.parametrize("mass, ok", [(8.0, True), (9.0, False)])
def test_an_airframe_too_heavy_for_px4_hover_thrust_is_a_clear_error(tmp_path: Path, mass: float, ok: bool) -> None:
    """quad_x hovers at 0.785 of full thrust with 8 kg and 0.88 with 9 kg: PX4 bounds
    MPC_THR_HOVER to [0.1, 0.8], so the second is refused in one line, not a traceback."""
    src = (REPO / "mixer" / "airframes" / "quad_x.toml").read_text()
    assert "mass = 4.34" in src
    frame = tmp_path / "frame.toml"
    frame.write_text(src.replace("mass = 4.34", f"mass = {mass}"))
    r = run_cli("--instance", "249", "--airframe", str(frame), "--duration", "0.2")
    assert "Traceback" not in r.stderr
    if ok:
        assert r.returncode == 0, r.stderr
    else:
        assert r.returncode == 2 and "hover thrust 0.88" in r.stderr and "MPC_THR_HOVER" in r.stderr, r.stderr
