"""Helpers for the tests that start the vehicle (their own tests: ``tests/sim_bridge/test_vehicle_process.py``).

* :func:`reserve_instance`: a PX4 SITL instance number whose three UDP ports
  (14540+i for the client, 14580+i and 18570+i for the vehicle) are free on
  127.0.0.1, held by a lock file so parallel test workers never share one.
* :class:`SimBridge`: the ``sim-bridge`` command (``python -m sim_bridge`` when
  the console script is missing) as a subprocess, started and stopped (SIGINT)
  with its exit status and output kept.
* :func:`connect` / :func:`drain` / :func:`wait_for`: pymavlink client helpers.
"""

from __future__ import annotations

import fcntl
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
LOCK_DIR = Path(tempfile.gettempdir())


def _udp_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


@contextmanager
def reserve_instance(lo: int = 180, hi: int = 250) -> Iterator[int]:
    """Yield a free instance number in [lo, hi), locked for the duration of the block.

    The default range stays clear of the companion's test blocks (100 + 20 per xdist
    worker, ``companion.pytest_plugin``) and of ``companion demo`` (first free from 0).
    """
    start = lo + (os.getpid() * 7) % (hi - lo)
    for k in range(hi - lo):
        i = lo + (start - lo + k) % (hi - lo)
        path = LOCK_DIR / f"sim-bridge-test-instance-{i}.lock"
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        if all(_udp_free(p) for p in (14540 + i, 14580 + i, 18570 + i)):
            try:
                yield i
            finally:
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)
            return
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
    raise RuntimeError("no free sim-bridge instance")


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


class SimBridge:
    """``python -m sim_bridge ARGS`` as a subprocess (use as a context manager)."""

    def __init__(self, *args: str, ready_timeout: float = 20.0) -> None:
        self.args = [*command(), *args]
        self._stderr = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            self.args, cwd=REPO, env=env(), stdout=subprocess.PIPE, stderr=self._stderr, text=True
        )
        self._lines: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.banner = self._wait_banner(ready_timeout)
        self.returncode: int | None = None
        self._stderr_text = ""

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line)

    def _wait_banner(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self._lines.get(timeout=0.1)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            if line.startswith("sim-bridge instance"):
                return line.strip()
        self.stop()
        raise RuntimeError(f"sim-bridge did not start (rc={self.proc.returncode}): {self.stderr}")

    @property
    def stderr(self) -> str:
        if self._stderr.closed:
            return self._stderr_text
        self._stderr.seek(0)
        return self._stderr.read()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal the process and wait; returns its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.returncode = self.proc.returncode
        return self.returncode

    def __enter__(self) -> SimBridge:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
        self._stderr_text = self.stderr
        self._stderr.close()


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
