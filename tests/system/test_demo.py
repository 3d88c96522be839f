"""``./scripts/demo``: the README's main job, end to end.

What a user gets from ``./scripts/demo`` (docs in ``scripts/demo`` and ``companion demo --help``):

* a flight of paper-helix by two processes (the bundled vehicle and the companion)
  with a summary table (RMS errors, loop timing, where the recording is and the
  ``rerun ...`` command that opens it), exit 0; a failed flight exits non-zero and
  says why;
* one recording of both processes: saved as two files that open as one flight, or
  streamed live into one viewer (``spawn``), or served (``serve``: what ``auto``
  picks without a display) with the vehicle streaming into the companion's server;
* Ctrl-C (SIGINT) mid-flight: it lands, stops the vehicle, closes the recording
  (``rerun rrd verify`` passes) and exits 130 without a traceback;
* a quiet install: pip's output goes to ``.venv/install.log``, shown only on failure.

Lockstep wherever the claim is not about real time (deterministic, and immune to
the load of this 2-core machine); the real-time test accepts a failed flight only
if it is reported as one, with the reason, and a valid recording.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from geopid.sitl.ports import instance_free, instance_ports, port_holders
from geopid.sitl.processes import ChildProcess
from geopid.view import entities as E
from tests.helpers.rerun import events, read_rrd, rrd_verify, wait_for_text

pytestmark = pytest.mark.sitl

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scripts" / "demo"
COMPANION = Path(sys.executable).parent / "companion"

SUMMARY_ROWS = (
    "attitude error RMS / max",
    "rate error |omega| RMS",
    "position error RMS",
    "loop rate",
    "loop jitter p50 / p99 / max",
    "missed deadlines",
    "recording",
)


class DemoRun:
    """The demo as a child process (its own session, like a terminal's foreground job),
    stdout and stderr in files."""

    def __init__(self, args: list[str], tmp: Path, cwd: Path = ROOT, env: dict[str, str] | None = None) -> None:
        self.out_path, self.err_path = tmp / "demo.out", tmp / "demo.err"
        self.child = ChildProcess(args, env=env, cwd=cwd, stdout_path=self.out_path, stderr_path=self.err_path)
        self.child.start()
        assert self.child.proc is not None
        self.proc = self.child.proc

    def wait(self, timeout: float = 600.0) -> int:
        try:
            return self.child.wait(timeout)
        finally:
            self.stop()

    def stop(self) -> None:
        self.child.kill()  # its whole session: the demo and the vehicle it started

    @property
    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    @property
    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")


@pytest.fixture
def demo(tmp_path):
    runs: list[DemoRun] = []

    def start(*args: str, script: bool = True, cwd: Path = ROOT, env: dict[str, str] | None = None) -> DemoRun:
        cmd = [str(DEMO)] if script else [str(COMPANION), "demo"]
        run = DemoRun(cmd + list(args), tmp_path, cwd, env)
        runs.append(run)
        return run

    yield start
    for r in runs:
        r.stop()


def common(tmp: Path, instance: int) -> list[str]:
    return [
        "--instance",
        str(instance),
        "--report",
        str(tmp / "report.json"),
        "--vehicle-log",
        str(tmp / "vehicle.log"),
    ]


def check_summary(stdout: str, files: list[Path]) -> None:
    """The table is there, with the RMS errors, the loop timing and how to open the recording."""
    for row in SUMMARY_ROWS:
        assert re.search(rf"^  {re.escape(row)} ", stdout, re.M), (row, stdout)
    for f in files:
        assert re.search(rf"^    saved to +{re.escape(str(f))}$", stdout, re.M), stdout
    assert re.search(rf"^    open it with +rerun {re.escape(' '.join(map(str, files)))}$", stdout, re.M), stdout


# --- exit 0 and a valid file ---------------------------------------------------------------------------


def test_demo_lockstep_flies_and_saves_one_valid_recording(demo, sitl_instance, tmp_path):
    rrd = tmp_path / "demo.rrd"
    run = demo("--lockstep", "--duration", "5", "--rerun", "save", str(rrd), *common(tmp_path, sitl_instance))
    assert run.wait() == 0, run.stderr[-4000:]
    assert "Traceback" not in run.stderr
    assert "Please be careful" not in run.stderr  # no pip/setuptools noise (it goes to .venv/install.log)
    files = [rrd, tmp_path / "demo.vehicle.rrd"]
    check_summary(run.stdout, files)
    assert re.search(r"^  result +ok$", run.stdout, re.M)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["ok"] and rep["scenario"] == "paper-helix" and rep["mission_flown_s"] == pytest.approx(5.0)
    assert rep["recording"]["files"] == [str(f) for f in files]
    res = rrd_verify(*files)
    assert res.returncode == 0 and "2 files verified without error" in res.stdout + res.stderr, res.stdout + res.stderr
    assert instance_free(sitl_instance)  # the vehicle it started is gone


def test_demo_real_time_saves_a_valid_recording_and_reports_how_it_went(demo, sitl_instance, tmp_path):
    """``./scripts/demo --duration 5 --rerun save PATH`` as a user types it (real time).

    On this loaded 2-core machine a real-time flight can lose the vehicle's state for
    longer than the stale timeout (measured at load 3 to 6: with the demo's 0.5 s, 14 of
    14 five-second demos flew; with the 0.2 s of ``fly``, 1 of 7 failed), and a test must
    not depend on the scheduler. So: exit 0 with ``ok``, or a failed flight that says why
    with a non-zero code; in both cases the summary and a valid recording of both
    processes.
    """
    rrd = tmp_path / "rt.rrd"
    run = demo("--duration", "5", "--rerun", "save", str(rrd), *common(tmp_path, sitl_instance))
    code = run.wait()
    assert "Traceback" not in run.stderr
    rep = json.loads((tmp_path / "report.json").read_text())
    assert not rep["lockstep"] and rep["timing"]["kind"] == "realtime" and rep["rate_hz"] == 250.0
    files = [rrd, tmp_path / "rt.vehicle.rrd"]
    check_summary(run.stdout, files)
    if code == 0:
        assert rep["ok"] and rep["mission_flown_s"] == pytest.approx(5.0, abs=0.05)
        assert re.search(r"^  result +ok$", run.stdout, re.M)
    else:
        assert code in (1, 3) and not rep["ok"] and rep["error"], (code, run.stderr[-3000:])
        assert re.search(rf"^  result +FAILED: {re.escape(rep['error'])}$", run.stdout, re.M)
        assert f"error: the demo flight failed: {rep['error']}" in run.stderr
    res = rrd_verify(*files)
    assert res.returncode == 0, res.stdout + res.stderr


# --- Ctrl-C ---------------------------------------------------------------------------------------------


def test_ctrl_c_mid_flight_lands_closes_the_recording_and_exits_130(demo, sitl_instance, tmp_path):
    rrd = tmp_path / "int.rrd"
    run = demo("--lockstep", "--duration", "30", "--rerun", "save", str(rrd), *common(tmp_path, sitl_instance))
    wait_for_text(run.err_path, "phase mission", run.proc)
    run.proc.send_signal(signal.SIGINT)  # to the demo process only, as a terminal's Ctrl-C reaches it
    assert run.wait() == 130, run.stderr[-3000:]
    err = run.stderr
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "interrupted (Ctrl-C): landing now" in err
    assert err.rstrip().splitlines()[-1].endswith("error: interrupted")
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["exit_code"] == 130 and not rep["ok"]
    assert [p["phase"] for p in rep["phases"]][-4:] == ["mission", "land", "disarm", "done"]  # it landed first
    assert 0.0 < rep["mission_flown_s"] < 30.0
    files = [rrd, tmp_path / "int.vehicle.rrd"]
    check_summary(run.stdout, files)
    res = rrd_verify(*files)  # both closed properly, the vehicle's too
    assert res.returncode == 0 and "2 files verified without error" in res.stdout + res.stderr, res.stdout + res.stderr
    ev = events(read_rrd(rrd), "companion")
    assert ("WARN", "interrupted (Ctrl-C): landing") in [(lv, x) for _, lv, x in ev]
    assert ev[-1][2] == "phase done"
    assert instance_free(sitl_instance)


# --- failures say why --------------------------------------------------------------------------------


def _pid_of_vehicle(instance: int) -> int:
    """The process holding the instance's offboard port: the vehicle the demo started."""
    for h in port_holders(*instance_ports(instance)["offboard"]):
        if h.pid is not None and "sim-bridge" in h.cmdline:
            return h.pid
    raise AssertionError(f"no sim-bridge --instance {instance} running")


def test_a_failed_demo_flight_exits_non_zero_and_says_why(demo, sitl_instance, tmp_path):
    rrd = tmp_path / "fail.rrd"
    run = demo("--lockstep", "--duration", "30", "--rerun", "save", str(rrd), *common(tmp_path, sitl_instance))
    wait_for_text(run.err_path, "phase mission", run.proc)
    os.kill(_pid_of_vehicle(sitl_instance), signal.SIGKILL)  # the bundled vehicle dies mid-flight
    assert run.wait() == 3, run.stderr[-3000:]
    assert "Traceback" not in run.stderr
    rep = json.loads((tmp_path / "report.json").read_text())
    assert not rep["ok"] and "no vehicle state for 1 s" in rep["error"]  # "stale state: ..." (C13)
    assert re.search(rf"^  result +FAILED: {re.escape(rep['error'])}$", run.stdout, re.M)
    assert f"error: the demo flight failed: {rep['error']}" in run.stderr
    assert "the bundled vehicle exited with code -9" in run.stderr
    assert rrd_verify(rrd).returncode == 0  # the companion's half is complete


def test_demo_refuses_an_instance_whose_ports_are_taken(demo, sitl_instance, tmp_path):
    _, port = instance_ports(sitl_instance)["offboard"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # someone else's vehicle is there
        run = demo(
            "--instance", str(sitl_instance), "--rerun", "off", "--vehicle-log", str(tmp_path / "v.log"), script=False
        )
        assert run.wait(120) == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--instance {sitl_instance}: its ports" in lines[0] and f"udp {port}" in lines[0]
    assert not (tmp_path / "v.log").exists()  # no vehicle was started


# --- one recording of both processes, live ------------------------------------------------------------


def test_demo_spawn_streams_both_processes_into_one_viewer(demo, sitl_instance, tmp_path):
    """``--rerun spawn`` (the default where a display exists): the companion and the vehicle
    stream into the same viewer under one recording id."""
    from geopid.view.screenshot import HeadlessViewer

    with HeadlessViewer() as viewer:  # the viewer rerun's spawn finds listening on its port
        run = demo(
            "--lockstep",
            "--duration",
            "3",
            "--rerun",
            f"spawn:{viewer.port}",
            "--recording-id",
            "demo-live",
            *common(tmp_path, sitl_instance),
        )
        assert run.wait() == 0, run.stderr[-3000:]
        assert f"streaming to the native viewer at {viewer.url}" in run.stderr
        rep = json.loads((tmp_path / "report.json").read_text())
        assert rep["recording"]["viewer_url"] == viewer.url and rep["recording"]["files"] == []
        end = max(p["t"] for p in rep["phases"])
        store, t0, t1 = viewer.wait_for_timeline(min_end_s=end)
        assert store.endswith(":demo-live") and t0 == 0.0
        assert [r.store_id for r in viewer.client.get_state().recordings] == [store]  # one flight
        paths = {e.entity_path for e in viewer.client.get_recording_schema(store, paths_only=True).entities}
        vehicle_side = {
            E.VEHICLE,
            E.VEHICLE_FRAME,
            E.VEHICLE_MOTORS,
            E.PATH_FLOWN,
            E.PLOT_BODY_RATE,
            E.events_path("vehicle"),
        }
        companion_side = {
            E.DESIRED,
            E.VEHICLE_THRUST,
            E.PATH_DESIRED,
            E.PLOT_ATT_ERR,
            E.PLOT_F_I,
            E.events_path("companion"),
        }
        assert {"/" + p for p in vehicle_side | companion_side} <= paths
        res = viewer.screenshot(tmp_path / "live.png")
        assert res.view_problems == []


def test_demo_auto_without_display_serves_and_saves_both_processes(demo, sitl_instance, tmp_path):
    """No display: ``auto`` serves (gRPC + web viewer on 127.0.0.1) and saves under
    out/flightview/; the vehicle streams into the companion's server, so a viewer that
    connects to it gets one recording of both."""
    from geopid.view.screenshot import HeadlessViewer

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    with HeadlessViewer() as viewer:
        run = demo(
            "--lockstep",
            "--duration",
            "30",
            "--recording-id",
            "demo-auto",
            *common(tmp_path, sitl_instance),
            script=False,
            cwd=tmp_path,
            env=env,
        )
        wait_for_text(run.err_path, "web viewer: http://127.0.0.1:", run.proc)
        url = re.search(r"serving at (rerun\+http://127\.0\.0\.1:\d+/proxy)", run.stderr).group(1)
        viewer.client.open([url])  # mid-flight, while the companion serves
        assert run.wait() == 0, run.stderr[-3000:]
        rep = json.loads((tmp_path / "report.json").read_text())
        store, _, _ = viewer.wait_for_timeline(min_end_s=max(p["t"] for p in rep["phases"]))
        assert store.endswith(":demo-auto")
        paths = {e.entity_path for e in viewer.client.get_recording_schema(store, paths_only=True).entities}
        assert {"/" + E.VEHICLE, "/" + E.PLOT_BODY_RATE, "/" + E.DESIRED, "/" + E.PLOT_ATT_ERR} <= paths
    saved = tmp_path / "out" / "flightview"
    files = [saved / "demo-auto.companion.rrd", saved / "demo-auto.vehicle.rrd"]
    assert rep["recording"]["files"] == [str(f) for f in files]
    assert rep["recording"]["grpc_url"] == url and rep["recording"]["web_url"].startswith("http://127.0.0.1:")
    check_summary(run.stdout, files)
    assert rrd_verify(*files).returncode == 0


# --- the quiet install (scripts/_venv.sh, shared by scripts/demo and scripts/test) ----------------------

SETUPTOOLS_NOISE = "Please be careful with folders in your working directory"

FAKE_VENV_PYTHON = textwrap.dedent(f"""\
    #!/usr/bin/env bash
    # stands in for .venv/bin/python: pip prints what setuptools prints, exits $FAKE_PIP_RC
    if [ "$1 $2 $3" = "-m pip install" ]; then
        echo "Obtaining file://$PWD"
        echo "  ********************************************************************************" >&2
        echo "  {SETUPTOOLS_NOISE} ($*)" >&2
        [ "${{FAKE_PIP_RC:-0}}" -ne 0 ] && echo "ERROR: Could not install packages ($*)" >&2
        exit "${{FAKE_PIP_RC:-0}}"
    fi
    exec {sys.executable} "$@"
""")


def _ensure_venv(tmp: Path, fresh: bool, rc: int = 0) -> subprocess.CompletedProcess:
    """Run ``ensure_venv`` in ``tmp`` with a fake pip; ``fresh``: no .venv yet (a fake
    ``python3 -m venv`` makes one)."""
    if not (tmp / "pyproject.toml").exists():
        (tmp / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    bindir = tmp / "fakebin"
    bindir.mkdir(exist_ok=True)
    fake_python = bindir / "venv-python"
    fake_python.write_text(FAKE_VENV_PYTHON)
    fake_python.chmod(0o755)
    system_py = bindir / "python3"
    system_py.write_text(
        textwrap.dedent(f"""\
        #!/usr/bin/env bash
        if [ "$1 $2" = "-m venv" ]; then mkdir -p "$3/bin" && cp {fake_python} "$3/bin/python"; exit 0; fi
        exec {sys.executable} "$@"
    """)
    )
    system_py.chmod(0o755)
    if not fresh:
        (tmp / ".venv" / "bin").mkdir(parents=True, exist_ok=True)
        (tmp / ".venv" / "bin" / "python").write_bytes(fake_python.read_bytes())
        (tmp / ".venv" / "bin" / "python").chmod(0o755)
    env = dict(os.environ, PYTHON=str(system_py), FAKE_PIP_RC=str(rc))
    return subprocess.run(
        ["bash", "-c", f"set -euo pipefail; source {ROOT / 'scripts' / '_venv.sh'}; ensure_venv"],
        cwd=tmp,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_install_output_goes_to_a_log_on_success(tmp_path):
    r = _ensure_venv(tmp_path, fresh=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 2 and lines[0].startswith("creating .venv with Python 3.")
    assert lines[1] == "installing . into .venv (log: .venv/install.log)"
    log = (tmp_path / ".venv" / "install.log").read_text()
    assert log.count(SETUPTOOLS_NOISE) == 2 and "--upgrade pip" in log and "install -e ." in log
    assert (tmp_path / ".venv" / ".installed-base").is_file()
    again = _ensure_venv(tmp_path, fresh=False)  # installed and unchanged: not a word
    assert again.returncode == 0 and again.stderr == "" and again.stdout == ""
    stamp = (tmp_path / ".venv" / ".installed-base").stat().st_mtime
    os.utime(tmp_path / "pyproject.toml", (stamp + 10, stamp + 10))  # pyproject.toml changed: install again
    changed = _ensure_venv(tmp_path, fresh=False)
    assert changed.returncode == 0 and changed.stderr == "installing . into .venv (log: .venv/install.log)\n"
    assert (tmp_path / ".venv" / "install.log").read_text().count(SETUPTOOLS_NOISE) == 3


def test_install_output_is_shown_when_pip_fails(tmp_path):
    r = _ensure_venv(tmp_path, fresh=False, rc=1)
    assert r.returncode == 1
    assert "ERROR: Could not install packages" in r.stderr and SETUPTOOLS_NOISE in r.stderr
    assert r.stderr.rstrip().endswith("error: installing . failed (exit 1); full output in .venv/install.log")
    assert not (tmp_path / ".venv" / ".installed-base").exists()  # tried again next time
