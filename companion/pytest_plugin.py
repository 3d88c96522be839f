"""pytest fixtures for SITL flight tests: the bundled vehicle and the companion as real processes.

Registered as the ``geopid_sitl`` plugin (pyproject ``[project.entry-points.pytest11]``),
so any project that installs this package gets the fixtures::

    def test_hover(sitl_vehicle, sitl_companion):
        vehicle = sitl_vehicle(scenario="hover", lockstep=True)
        run = sitl_companion(vehicle, "fly", "--lockstep", "--duration", "5")
        assert run.wait(120) == 0
        assert run.report()["pos_rms_m"] < 0.05

Fixtures:

* ``sitl_instance``: a free SITL instance number (its four ports checked free,
  :mod:`companion.sitl`). Each pytest-xdist worker draws from its own block
  (``gwN`` -> ``BASE + 20 N`` .. ``+19``, ``BASE`` = ``$GEOPID_SITL_INSTANCE_BASE``
  or 100) so that parallel workers never race for the same ports.
* ``sitl_vehicle``: a factory ``(scenario=None, lockstep=False, extra_args=(),
  instance=None) -> VehicleProcess``: starts ``sim-bridge --instance N`` and waits
  until it listens.
* ``sitl_companion``: a factory ``(vehicle, subcommand, *args) -> CompanionRun``:
  starts ``companion SUBCOMMAND --url <the vehicle's> ... --report <tmp>``.

Every process a fixture started is stopped at teardown (SIGTERM, then SIGKILL),
also when the test fails or is interrupted; the children also get SIGTERM
from the kernel if pytest itself dies (``PR_SET_PDEATHSIG``). Logs go to the
test's ``tmp_path`` and are attached to the failure report.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from companion.sitl import VehicleProcess, _child_setup, instance_free, stop_process_group

BLOCK = 20


def _worker_index(config: pytest.Config) -> int:
    wid = os.environ.get("PYTEST_XDIST_WORKER", "")
    if wid.startswith("gw") and wid[2:].isdigit():
        return int(wid[2:])
    return 0


class _InstancePool:
    """Hands out free instance numbers from this worker's block, never the same twice at once."""

    def __init__(self, base: int) -> None:
        self.base = base
        self.taken: set[int] = set()

    def take(self) -> int:
        for _ in range(3):
            for i in range(self.base, self.base + BLOCK):
                if i not in self.taken and instance_free(i):
                    self.taken.add(i)
                    return i
            time.sleep(0.5)  # ports of a just-stopped vehicle may still be closing
        raise RuntimeError(f"no free SITL instance in {self.base}..{self.base + BLOCK - 1}")

    def give_back(self, i: int) -> None:
        self.taken.discard(i)


@pytest.fixture(scope="session")
def _sitl_pool(request: pytest.FixtureRequest) -> _InstancePool:
    base = int(os.environ.get("GEOPID_SITL_INSTANCE_BASE", "100"))
    return _InstancePool(base + BLOCK * _worker_index(request.config))


@pytest.fixture
def sitl_instance(_sitl_pool: _InstancePool) -> Iterator[int]:
    """A free SITL instance number for this test (its ports checked free)."""
    i = _sitl_pool.take()
    try:
        yield i
    finally:
        _sitl_pool.give_back(i)


def _companion_command() -> list[str]:
    beside = Path(sys.executable).parent / "companion"
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    return [sys.executable, "-m", "companion.cli"]


class CompanionRun:
    """A ``companion`` child process (see :func:`sitl_companion`).

    Attributes:
        args: the command line. report_path: its ``--report`` JSON (fly/demo).
        log_path: its stderr; out_path: its stdout.
    """

    def __init__(
        self,
        args: list[str],
        out_path: Path,
        log_path: Path,
        report_path: Path | None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.args = args
        self.out_path = out_path
        self.log_path = log_path
        self.report_path = report_path
        self._out = open(out_path, "wb")
        self._err = open(log_path, "wb")
        self.proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=self._out,
            stderr=self._err,
            env={**os.environ, **(env or {})},
            preexec_fn=_child_setup,
        )
        self.started = time.monotonic()

    def wait(self, timeout: float) -> int:
        """Wait for the exit code; on timeout the process is killed and TimeoutError raised."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise TimeoutError(
                f"companion did not finish within {timeout:g} s: {' '.join(self.args)}\n{self.stderr()[-3000:]}"
            ) from None

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def stderr(self) -> str:
        self._err.flush()
        return self.log_path.read_text(errors="replace")

    def stdout(self) -> str:
        self._out.flush()
        return self.out_path.read_text(errors="replace")

    def report(self) -> dict[str, Any]:
        """The JSON summary it wrote (``--report``)."""
        if self.report_path is None or not self.report_path.exists():
            raise AssertionError(f"no report written; stderr:\n{self.stderr()[-3000:]}")
        return json.loads(self.report_path.read_text())

    def signal(self, sig: int = signal.SIGINT) -> None:
        if self.alive:
            self.proc.send_signal(sig)

    def stop(self, timeout: float = 5.0) -> None:
        stop_process_group(self.proc, timeout)
        for f in (self._out, self._err):
            if not f.closed:
                f.close()


@pytest.fixture
def sitl_vehicle(
    _sitl_pool: _InstancePool, tmp_path: Path, request: pytest.FixtureRequest
) -> Iterator[Callable[..., VehicleProcess]]:
    """Factory: start a bundled vehicle (``sim-bridge``) on a free instance; stopped at teardown."""
    started: list[VehicleProcess] = []

    def start(
        scenario: str | None = None,
        lockstep: bool = False,
        extra_args: Sequence[str] = (),
        instance: int | None = None,
        ready_timeout: float = 20.0,
    ) -> VehicleProcess:
        i = _sitl_pool.take() if instance is None else int(instance)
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
        _sitl_pool.give_back(v.instance)
    _attach_logs(request, [v.log_path for v in started if v.log_path is not None])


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
        cmd = _companion_command() + [subcommand, "--url", url]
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
    _attach_logs(request, [r.log_path for r in runs])


def _attach_logs(request: pytest.FixtureRequest, paths: Sequence[Path]) -> None:
    rep = getattr(request.node, "rep_call", None)
    if rep is None or not rep.failed:
        return
    for p in paths:
        if p.exists():
            text = p.read_text(errors="replace")[-4000:]
            request.node.add_report_section("call", f"log {p.name}", text)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[Any]) -> Iterator[None]:
    outcome = yield
    rep = outcome.get_result()
    if rep.when == "call":
        item.rep_call = rep  # type: ignore[attr-defined]
