"""Start and stop the bundled vehicle (``sim-bridge``) as a child process, on a free instance.

Used by ``companion demo`` and by the pytest plugin. The companion never
imports ``sim_bridge``: the vehicle is a separate process and the two meet only
over MAVLink on 127.0.0.1 (docs/CONTRACTS.md).

PX4 SITL port plan for instance ``i`` (ARCHITECTURE.md section 4): the vehicle's
offboard link binds UDP ``14580+i`` and sends to ``14540+i`` (where the
companion listens), its GCS link binds ``18570+i`` and sends to 14550, and the
simulator interface is TCP ``4560+i``. An instance is *free* when all four of
its own ports can be bound (no ``SO_REUSEADDR``, so any socket already there
counts). A small race remains between the check and the child binding; the
pytest plugin avoids it across xdist workers by giving each worker its own
block of instance numbers.

Children are started in their own session (Ctrl-C in a terminal reaches us,
not them: we stop them in order) and, on Linux, with ``PR_SET_PDEATHSIG`` so
that they get SIGTERM if we die without cleaning up: no orphans.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from companion.urls import sitl_url

MAX_INSTANCE = 250


def instance_ports(instance: int) -> dict[str, tuple[str, int]]:
    """The local ports instance ``i`` uses: name -> (protocol, port)."""
    i = int(instance)
    return {
        "companion": ("udp", 14540 + i),
        "offboard": ("udp", 14580 + i),
        "gcs": ("udp", 18570 + i),
        "simulator": ("tcp", 4560 + i),
    }


def port_free(proto: str, port: int, host: str = "0.0.0.0") -> bool:
    """Whether ``proto`` port ``port`` can be bound on ``host`` right now."""
    kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
    try:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind((host, port))
        return True
    except OSError:
        return False


def kill_process_group(p: subprocess.Popen | None) -> None:
    """SIGKILL the session of child ``p`` (started with :func:`_child_setup`) and reap it."""
    if p is None or p.poll() is not None:
        return
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait(timeout=5.0)


def stop_process_group(p: subprocess.Popen | None, timeout: float = 5.0) -> None:
    """SIGTERM the session of child ``p``, SIGKILL after ``timeout`` s; reaped either way."""
    if p is None or p.poll() is not None:
        return
    try:
        os.killpg(p.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass  # it died meanwhile: the wait below only reaps it
    try:
        p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill_process_group(p)


def instance_free(instance: int) -> bool:
    """All four ports of ``instance`` are free."""
    return all(port_free(proto, port) for proto, port in instance_ports(instance).values())


def find_free_instance(start: int = 0, stop: int = MAX_INSTANCE) -> int:
    """The first free instance number in ``[start, stop)``; RuntimeError if none."""
    for i in range(int(start), int(stop)):
        if instance_free(i):
            return i
    raise RuntimeError(f"no free SITL instance in {start}..{stop - 1} (ports 14540+i, 14580+i, 18570+i, 4560+i)")


def sim_bridge_command() -> list[str]:
    """How to start ``sim-bridge``: the console script beside this Python, on PATH, or ``-m``."""
    beside = Path(sys.executable).parent / "sim-bridge"
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which("sim-bridge")
    if found:
        return [found]
    return [sys.executable, "-m", "sim_bridge.cli"]


def _child_setup() -> None:  # runs in the child between fork and exec
    os.setsid()
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except OSError:
            pass


class VehicleProcess:
    """A ``sim-bridge --instance N`` child process.

    Args:
        instance: SITL instance number (ports above).
        scenario: ``--scenario`` (name or path), or None.
        lockstep: ``--lockstep``.
        extra_args: more ``sim-bridge`` arguments.
        log_path: where its stdout and stderr go (None: inherited).
        env: extra environment variables.
    """

    def __init__(
        self,
        instance: int,
        scenario: str | None = None,
        lockstep: bool = False,
        extra_args: Sequence[str] = (),
        log_path: str | Path | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.instance = int(instance)
        self.args = sim_bridge_command() + ["--instance", str(self.instance)]
        if scenario is not None:
            self.args += ["--scenario", str(scenario)]
        if lockstep:
            self.args.append("--lockstep")
        self.args += list(extra_args)
        self.log_path = Path(log_path) if log_path is not None else None
        self.env = {**os.environ, **(env or {})}
        self.proc: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None

    @property
    def url(self) -> str:
        """The URL the companion listens on for this vehicle (loopback)."""
        return sitl_url(self.instance)

    def start(self) -> VehicleProcess:
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT if self._log else None,
            env=self.env,
            preexec_fn=_child_setup,
        )
        return self

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_ready(self, timeout: float = 10.0) -> None:
        """Wait until the vehicle has bound its offboard port (or died: RuntimeError)."""
        _proto, port = instance_ports(self.instance)["offboard"]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not self.alive:
                raise RuntimeError(f"sim-bridge exited with code {self.returncode}{self._tail()}")
            if not port_free("udp", port):
                return
            time.sleep(0.02)
        raise RuntimeError(
            f"sim-bridge instance {self.instance} did not bind UDP {port} within {timeout:g} s{self._tail()}"
        )

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def _tail(self, n: int = 15) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        lines = self.log_path.read_text(errors="replace").splitlines()[-n:]
        return (": " + " | ".join(lines)) if lines else ""

    def kill(self) -> None:
        """SIGKILL at once (tests: the vehicle dies mid-flight)."""
        kill_process_group(self.proc)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout`` s; returns the exit code."""
        p = self.proc
        stop_process_group(p, timeout)
        if self._log is not None:
            self._log.close()
            self._log = None
        return None if p is None else p.returncode

    def __enter__(self) -> VehicleProcess:
        return self.start() if self.proc is None else self

    def __exit__(self, *exc: object) -> None:
        self.stop()
