"""pytest fixtures for SITL flight tests: the bundled vehicle and the companion as real processes.

Registered as the ``geopid_sitl`` plugin (pyproject ``[project.entry-points.pytest11]``),
so any project that installs this package gets the fixtures::

    def test_hover(sitl_vehicle, sitl_companion):
        vehicle = sitl_vehicle(scenario="hover", lockstep=True)
        run = sitl_companion(vehicle, "fly", "--lockstep", "--duration", "5")
        assert run.wait(120) == 0
        assert run.report()["pos_rms_m"] < 0.05

Fixtures:

* ``sitl_instance``: a SITL instance number leased for the test
  (:mod:`geopid.sitl.instances`: its ports, and the ones it shares with the
  instances 40 apart, locked against every other process and pytest-xdist
  worker, and checked free). Leases are drawn from ``BASE`` .. 249 (``BASE`` =
  ``$GEOPID_SITL_INSTANCE_BASE`` or 100), worker ``gwN`` searching from
  ``BASE + 20 N`` so that workers seldom try the same one first.
* ``sitl_vehicle``: a factory ``(scenario=None, lockstep=False, extra_args=(),
  instance=None, ready_timeout=20) -> VehicleProcess``: starts ``sim-bridge
  --instance N`` on a leased instance (or ``instance``) and waits until it holds
  its ports; if it cannot, the error names who holds them.
* ``sitl_companion``: a factory ``(vehicle, subcommand, *args, env=None) -> CompanionRun``:
  starts ``companion SUBCOMMAND --url <the vehicle's> ... --report <tmp>``.

Option ``--sitl-keep-logs DIR``: every vehicle ``sitl_vehicle`` starts writes PX4 ULog
flight logs (``sim-bridge --ulog``, one ``.ulg`` per flight) into the test's ``tmp_path``; after
the test, the logs of a failed test are moved to ``DIR/<test id>/`` and the report says where
(a section of the test's report and a summary at the end of the run), and the logs of a
passed test are deleted. Compare them with the last good run in Flight Review or PlotJuggler.

Every process a fixture started is stopped at teardown (SIGTERM, then SIGKILL),
also when the test fails or is interrupted; the children also get SIGTERM
from the kernel if pytest itself dies (``PR_SET_PDEATHSIG``). Logs go to the
test's ``tmp_path`` and are attached to the failure report.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
from collections.abc import Callable, Generator, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from geopid.sitl.instances import InstanceLease, allocate, try_lease
from geopid.sitl.ports import MAX_INSTANCE
from geopid.sitl.processes import CompanionProcess, VehicleProcess, companion_command

BLOCK = 20
KEEP_LOGS_OPTION = "--sitl-keep-logs"
_companion_command = companion_command  # the name tests used before the launcher moved here


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("geopid-sitl", "SITL flight tests (geopid.sitl)")
    group.addoption(
        KEEP_LOGS_OPTION,
        metavar="DIR",
        default=None,
        help="vehicles write ULog flight logs (sim-bridge --ulog); keep those of failed tests in DIR/<test id>/, "
        "delete those of passed tests",
    )


def _keep_logs_dir(config: pytest.Config) -> Path | None:
    value = config.getoption(KEEP_LOGS_OPTION, default=None)
    return Path(value).resolve() if value else None


def _worker_index() -> int:
    wid = os.environ.get("PYTEST_XDIST_WORKER", "")
    if wid.startswith("gw") and wid[2:].isdigit():
        return int(wid[2:])
    return 0


class _InstancePool:
    """Leases instances for this pytest process (:func:`geopid.sitl.instances.allocate`)."""

    def __init__(self, base: int, first: int | None = None) -> None:
        self.base = base
        self.first = base if first is None else first
        self.leases: dict[int, InstanceLease] = {}

    def take(self) -> int:
        """A leased instance number (held until :meth:`give_back`)."""
        lease = allocate(self.base, MAX_INSTANCE, first=self.first)
        self.leases[lease.instance] = lease
        return lease.instance

    def hold(self, i: int) -> bool:
        """Lease instance ``i`` if not ours already; whether it is ours now."""
        if i in self.leases:
            return True
        lease = try_lease(i)
        if lease is None:
            return False
        self.leases[i] = lease
        return True

    def give_back(self, i: int) -> None:
        lease = self.leases.pop(i, None)
        if lease is not None:
            lease.release()

    def release_all(self) -> None:
        for i in list(self.leases):
            self.give_back(i)


@pytest.fixture(scope="session")
def _sitl_pool() -> Iterator[_InstancePool]:
    base = int(os.environ.get("GEOPID_SITL_INSTANCE_BASE", "100"))
    first = base + BLOCK * _worker_index()
    pool = _InstancePool(base, first if first < MAX_INSTANCE else base)
    yield pool
    pool.release_all()


@pytest.fixture
def sitl_instance(_sitl_pool: _InstancePool) -> Iterator[int]:
    """A SITL instance number leased for this test (its ports locked and checked free)."""
    i = _sitl_pool.take()
    try:
        yield i
    finally:
        _sitl_pool.give_back(i)


class CompanionRun(CompanionProcess):
    """A ``companion`` child process (see :func:`sitl_companion`).

    Attributes:
        args: the command line. report_path: its ``--report`` JSON (fly/demo).
        log_path: its stderr; out_path: its stdout. started: monotonic start time.
    """

    def __init__(
        self,
        args: list[str],
        out_path: Path,
        log_path: Path,
        report_path: Path | None,
        env: dict[str, str] | None = None,
    ) -> None:
        super().__init__([], env=env, stdout_path=out_path, stderr_path=log_path, command=args)
        self.out_path = out_path
        self.log_path = log_path
        self.report_path = report_path
        self.start()
        self.started = self.started_at

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the exit code; on timeout the process is killed and TimeoutError raised."""
        try:
            return super().wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise TimeoutError(
                f"companion did not finish within {timeout} s: {' '.join(self.args)}\n{self.stderr()[-3000:]}"
            ) from None

    def stderr(self) -> str:
        return self.stderr_text()

    def stdout(self) -> str:
        return self.stdout_text()

    def report(self) -> dict[str, Any]:
        """The JSON summary it wrote (``--report``)."""
        if self.report_path is None or not self.report_path.exists():
            raise AssertionError(f"no report written; stderr:\n{self.stderr()[-3000:]}")
        report: dict[str, Any] = json.loads(self.report_path.read_text())
        return report

    def signal(self, sig: int = signal.SIGINT) -> None:
        self.send_signal(sig)


@pytest.fixture
def sitl_vehicle(
    _sitl_pool: _InstancePool, tmp_path: Path, request: pytest.FixtureRequest
) -> Iterator[Callable[..., VehicleProcess]]:
    """Factory: start a bundled vehicle (``sim-bridge``) on a leased instance; stopped at teardown."""
    started: list[VehicleProcess] = []
    taken: list[int] = []
    keep_dir = _keep_logs_dir(request.config)
    ulog_dirs: list[Path] = []

    def start(
        scenario: str | None = None,
        lockstep: bool = False,
        extra_args: Sequence[str] = (),
        instance: int | None = None,
        ready_timeout: float = 20.0,
    ) -> VehicleProcess:
        if instance is None:
            i = _sitl_pool.take()
            taken.append(i)
        else:  # the test's own instance (a restart), or one it chose: leased if it can be
            i = int(instance)
            if i not in _sitl_pool.leases and _sitl_pool.hold(i):
                taken.append(i)
        if keep_dir is not None and "--ulog" not in extra_args:
            ulog_dir = tmp_path / f"ulog-{i}-{len(started)}"
            ulog_dirs.append(ulog_dir)
            extra_args = [*extra_args, "--ulog", str(ulog_dir)]
        v = VehicleProcess(
            i,
            scenario=scenario,
            lockstep=lockstep,
            extra_args=extra_args,
            log_path=tmp_path / f"sim-bridge-{i}-{len(started)}.log",
        )
        started.append(v)
        v.start()
        v.wait_ready(ready_timeout)
        return v

    yield start
    for v in started:
        v.stop()
    for i in taken:
        _sitl_pool.give_back(i)
    _attach_logs(request, [v.log_path for v in started if v.log_path is not None])
    if keep_dir is not None:
        _keep_or_delete_flight_logs(request, keep_dir, ulog_dirs)


@pytest.fixture
def sitl_companion(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Callable[..., CompanionRun]]:
    """Factory: start ``companion SUBCOMMAND`` against a vehicle; stopped at teardown.

    ``sitl_companion(vehicle, "fly", "--lockstep", ...)`` adds ``--url`` (the vehicle's)
    and, for ``fly``, ``--report`` (read it with ``run.report()``).
    """
    runs: list[CompanionRun] = []

    def start(
        vehicle: VehicleProcess | str, subcommand: str = "fly", *args: str, env: dict[str, str] | None = None
    ) -> CompanionRun:
        url = vehicle if isinstance(vehicle, str) else vehicle.url
        n = len(runs)
        cmd = companion_command() + [subcommand, "--url", url]
        report = None
        if subcommand == "fly" and "--report" not in args:
            report = tmp_path / f"companion-{n}.json"
            cmd += ["--report", str(report)]
        cmd += list(args)
        run = CompanionRun(cmd, tmp_path / f"companion-{n}.out", tmp_path / f"companion-{n}.err", report, env)
        runs.append(run)
        return run

    yield start
    for r in runs:
        r.stop()
    _attach_logs(request, [r.stderr_path for r in runs])


def _attach_logs(request: pytest.FixtureRequest, paths: Sequence[Path]) -> None:
    rep = request.node.stash.get(_CALL_REPORT, None)
    if rep is None or not rep.failed:
        return
    for p in paths:
        if p.exists():
            text = p.read_text(errors="replace")[-4000:]
            # "teardown": pytest shows a failed test's teardown sections; a "call" one added now it does not
            request.node.add_report_section("teardown", f"log {p.name}", text)


_KEPT_LOGS = pytest.StashKey[list[tuple[str, Path]]]()


def _test_failed(request: pytest.FixtureRequest) -> bool:
    rep = request.node.stash.get(_CALL_REPORT, None)
    return rep is None or rep.failed  # no call report: the set-up failed (or the run was interrupted)


def _keep_or_delete_flight_logs(request: pytest.FixtureRequest, keep_dir: Path, ulog_dirs: Sequence[Path]) -> None:
    """After the vehicles stopped (their logs closed): a failed test's ``.ulg`` files go to
    ``keep_dir/<test id>/`` (one folder per vehicle), a passed test's are deleted."""
    if not _test_failed(request):
        for d in ulog_dirs:
            shutil.rmtree(d, ignore_errors=True)
        return
    dest = keep_dir / _safe_name(request.node.nodeid)
    kept: list[Path] = []
    for d in ulog_dirs:
        for p in sorted(d.rglob("*.ulg")):
            target = dest / d.name / p.relative_to(d)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(p, target)
            kept.append(target)
        shutil.rmtree(d, ignore_errors=True)
    if not kept:  # no vehicle armed
        return
    text = "\n".join(str(p) for p in kept)
    request.node.add_report_section("teardown", "sitl flight logs", f"ULog flight logs kept in {dest}:\n{text}")
    request.config.stash.setdefault(_KEPT_LOGS, []).append((request.node.nodeid, dest))


def _safe_name(nodeid: str) -> str:
    """A test id as one directory name (``tests/x.py::test_a[1]`` -> ``tests_x.py__test_a_1_``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", nodeid)[:200]


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    kept = config.stash.get(_KEPT_LOGS, [])
    if not kept:
        return
    terminalreporter.section("SITL flight logs of failed tests")
    for nodeid, dest in kept:
        terminalreporter.write_line(f"{nodeid}: {dest}")


_CALL_REPORT = pytest.StashKey[pytest.TestReport]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[Any]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    rep: pytest.TestReport = yield
    if rep.when == "call":
        item.stash[_CALL_REPORT] = rep
    return rep
