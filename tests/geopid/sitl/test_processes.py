"""The launcher (:mod:`geopid.sitl.processes`): own session, stop by signal then SIGKILL, status and output kept."""

from __future__ import annotations

import os
import signal
import sys

from geopid.sitl.processes import ChildProcess

IGNORES_TERM = (
    "import signal, sys, time\n"
    "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
    "print('up', flush=True); print('err line', file=sys.stderr, flush=True)\n"
    "time.sleep(60)\n"
)


def _wait_text(child: ChildProcess, text: str) -> None:
    import time

    deadline = time.monotonic() + 20
    while text not in child.stdout_text():
        assert time.monotonic() < deadline and child.alive, child.stderr_text()
        time.sleep(0.02)


def test_a_child_runs_in_its_own_session_and_its_output_is_kept_after_stop() -> None:
    child = ChildProcess([sys.executable, "-c", IGNORES_TERM]).start()
    _wait_text(child, "up")
    assert os.getsid(child.pid) == child.pid != os.getsid(0)
    assert child.stop(timeout=0.5) == -signal.SIGKILL  # SIGTERM ignored: SIGKILL after the timeout
    assert child.stdout_text() == "up\n" and child.stderr_text() == "err line\n"
    assert child.returncode == -signal.SIGKILL


def test_sigint_stops_a_child_that_handles_it(tmp_path) -> None:
    code = (
        "import time\ntry:\n    print('up', flush=True); time.sleep(60)\nexcept KeyboardInterrupt:\n    print('bye')\n"
    )
    child = ChildProcess([sys.executable, "-c", code], log_path=tmp_path / "log").start()
    _wait_text(child, "up")
    assert child.stop(sig=signal.SIGINT) == 0
    assert (tmp_path / "log").read_text() == "up\nbye\n"
