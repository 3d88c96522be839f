"""Helpers for the tests that start the vehicle (their own tests: ``tests/sim_bridge/test_vehicle_process.py``).

Built on the one launcher and allocator, :mod:`geopid.sitl`:

* :func:`reserve_instance`: a PX4 SITL instance leased for the block
  (:func:`geopid.sitl.instances.reserve`: every port it uses, the ones it shares
  with instances 40 apart included, locked against every other process and
  checked free on the machine).
* :class:`SimBridge`: the ``sim-bridge`` command (``python -m sim_bridge`` when
  the console script is missing) as a :class:`geopid.sitl.processes.VehicleProcess`,
  started, stopped (SIGINT) with its exit status and output kept; a vehicle that
  cannot start says who holds its ports.
* :func:`connect` / :func:`drain` / :func:`wait_for`: pymavlink client helpers.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from geopid.sitl.instances import reserve
from geopid.sitl.ports import port_free
from geopid.sitl.processes import VehicleProcess, VehicleStartError

REPO = Path(__file__).resolve().parents[2]


def _udp_free(port: int) -> bool:
    return port_free("udp", port, "127.0.0.1")


@contextmanager
def reserve_instance(lo: int = 180, hi: int = 250) -> Iterator[int]:
    """Yield an instance number in [lo, hi), leased for the duration of the block.

    The search starts at a place that depends on our pid, so that parallel test
    workers seldom try the same instance first; exclusivity comes from the lease.
    """
    with reserve(lo, hi, first=lo + (os.getpid() * 7) % (hi - lo)) as i:
        yield i


def command() -> list[str]:
    """The ``sim-bridge`` console script of this interpreter's environment, else ``python -m sim_bridge``."""
    script = Path(sys.executable).parent / "sim-bridge"
    return [str(script)] if script.exists() else [sys.executable, "-m", "sim_bridge"]


def env() -> dict[str, str]:
    """Environment for a subprocess that imports the project from this checkout."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    e["PYTHONUNBUFFERED"] = "1"
    return e


def _instance_of(args: tuple[str, ...]) -> int:
    for k, a in enumerate(args[:-1]):
        if a == "--instance":
            return int(args[k + 1])
    return 0


class SimBridge:
    """``sim-bridge ARGS`` as a subprocess (use as a context manager); started and ready on return.

    Attributes: ``args`` (command line), ``proc`` (the ``subprocess.Popen``), ``banner``
    (its first line), ``returncode`` (after :meth:`stop`), ``stderr`` (text so far).
    """

    def __init__(self, *args: str, ready_timeout: float = 20.0) -> None:
        self.vehicle = VehicleProcess(_instance_of(args), extra_args=args, command=command(), env=env(), cwd=REPO)
        self.args = self.vehicle.args
        self.vehicle.start()
        assert self.vehicle.proc is not None
        self.proc = self.vehicle.proc
        self.returncode: int | None = None
        self.banner = self._wait_banner(ready_timeout)

    def _wait_banner(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        try:
            self.vehicle.wait_ready(timeout)
            while time.monotonic() < deadline:  # printed just after the ports are bound
                for line in self.vehicle.stdout_text().splitlines():
                    if line.startswith("sim-bridge instance"):
                        return line.strip()
                if not self.vehicle.alive:
                    break
                time.sleep(0.02)
            raise VehicleStartError(self.vehicle.failure("sim-bridge printed no banner;"))
        except VehicleStartError as exc:
            self.stop()
            raise RuntimeError(f"sim-bridge did not start (rc={self.proc.returncode}): {exc}") from None

    @property
    def stderr(self) -> str:
        return self.vehicle.stderr_text()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal the process and wait (SIGKILL after ``timeout`` s); returns its exit status."""
        self.vehicle.stop(timeout, sig)
        self.returncode = self.proc.returncode
        return self.returncode

    def __enter__(self) -> SimBridge:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def connect(instance: int, port: int | None = None, source_system: int = 255, source_component: int = 190) -> Any:
    """A pymavlink connection listening where the vehicle's offboard link sends (14540+i)."""
    from pymavlink import mavutil

    p = 14540 + instance if port is None else port
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{p}", source_system=source_system, source_component=source_component, dialect="common"
    )
    # The onboard link streams ~450 messages/s (PX4's defaults): with the default receive
    # buffer a client that pauses reading loses the next datagrams, COMMAND_ACKs included.
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    return conn


def drain(conn: Any) -> int:
    """Discard every message already received (so a wait sees only what comes next)."""
    n = 0
    while conn.recv_match(blocking=False) is not None:
        n += 1
    return n


def wait_for(
    conn: Any, mtype: str | list[str], cond: Callable[[Any], bool] = lambda m: True, timeout: float = 5.0
) -> Any:
    """The first message of ``mtype`` satisfying ``cond`` within ``timeout`` s, or None."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        m = conn.recv_match(type=mtype, blocking=True, timeout=min(left, 0.5))
        if m is not None and cond(m):
            return m
