"""``companion run``: hold the link, wait for a mission command, fly it, and keep going.

**How to command it** (our choice: a local UNIX stream socket, one text line per
command, one JSON line per answer; only the user who owns the socket file can
talk to it, and nothing is reachable from the network). The socket path is
``--control PATH`` (default :func:`default_control_path`), and ``companion ctl
COMMAND`` is the client::

    status                         {"ok": true, "state": "idle"|"flying"|"no-vehicle", "phase": ..., "vehicle": {...}}
    fly [SCENARIO] [--mode M] [--duration S] [--set section.key=value ...]
                                   start a flight (answers at once; "busy" while one flies)
    land                           cut the current flight short: land and disarm
    stop                           stop the offboard stream now (the vehicle's failsafe takes over)
    wait [TIMEOUT_S]               answer when no flight is running, with the last flight's summary
    stall SECONDS                  fault test: block the control loop for SECONDS (at most 30), heartbeats go on
    quit                           leave (refused while flying: land first)

The scenario, mode, rate and lockstep given on the ``run`` command line are the
defaults of every ``fly``. A flight runs in the daemon's main thread with the
same loop drivers as ``companion fly``; commands that arrive during a flight are
handled between two control ticks (never inside one).

**Vehicle loss** (nothing heard from the vehicle's autopilot for the heartbeat
timeout): with ``--on-loss reconnect`` (the default here) the daemon says so,
forgets the vehicle and waits for a heartbeat again; the next ``fly`` sets the
streams up anew. ``--on-loss exit`` leaves with exit code 3. A flight that ended
on a *stale state* while the vehicle was still heard (issue 9, C13: a busy
machine, a burst of loss) is not a lost vehicle: the daemon keeps the link and
waits for the next command.

Every answer handed to the control socket is written before the daemon exits
(C10: ``quit`` used to race the process exit and the client read "the daemon
closed the connection").
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import shlex
import socket
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as M

from companion import console
from companion.flight import Flight, TickOutput
from companion.link import LinkError, MavLink, text_rate_limit
from companion.loop import Interrupt
from companion.memory import release_free_heap
from companion.outputs import OutputMode
from companion.session import (
    EXIT_INTERRUPTED,
    EXIT_LINK_LOST,
    EXIT_OK,
    FlyOptions,
    SessionError,
    connect,
    fly_mission,
    load_setup,
    open_recorder,
)
from geopid.scenario import ScenarioError


def default_control_path(url_port: int | None = None) -> Path:
    """``$XDG_RUNTIME_DIR/companion-PORT.sock``, else ``/tmp/companion-UID-PORT.sock`` (a run-time default, the same for ``run`` and ``ctl``)."""
    tag = str(url_port) if url_port else "0"
    base = os.environ.get("XDG_RUNTIME_DIR")
    if base and os.path.isdir(base):
        return Path(base) / f"companion-{tag}.sock"
    return Path("/tmp") / f"companion-{os.getuid()}-{tag}.sock"


@dataclass
class _Request:
    line: str
    reply: queue.Queue[dict[str, Any]]


class ControlServer:
    """A UNIX socket server that turns each line into a :class:`_Request` on ``requests``."""

    CLOSE_WAIT_S = 2.0  # close() waits this long for answers still being written

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.requests: queue.Queue[_Request] = queue.Queue()
        self._stop = threading.Event()
        self._inflight = 0  # requests read whose answer is not written yet
        self._inflight_cv = threading.Condition()
        if self.path.exists():
            if self._alive():
                raise SessionError(f"--control {self.path}: another companion daemon is listening there")
            self.path.unlink()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._sock.bind(str(self.path))
        except OSError as exc:
            raise SessionError(f"--control {self.path}: cannot create the socket: {exc.strerror}") from None
        os.chmod(self.path, 0o600)
        self._sock.listen(8)
        self._sock.settimeout(0.2)
        self._thread = threading.Thread(target=self._accept_loop, name="companion-control", daemon=True)
        self._thread.start()

    def _alive(self) -> bool:
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                s.settimeout(0.5)
                s.connect(str(self.path))
                return True
        except OSError:
            return False

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        with conn:
            f = conn.makefile("rwb")
            for raw in f:
                line = raw.decode(errors="replace").strip()
                if not line:
                    continue
                req = _Request(line, queue.Queue(maxsize=1))
                with self._inflight_cv:
                    self._inflight += 1
                try:
                    self.requests.put(req)
                    answer = req.reply.get()
                    try:
                        f.write((json.dumps(answer) + "\n").encode())
                        f.flush()
                    except OSError:
                        return
                finally:
                    with self._inflight_cv:
                        self._inflight -= 1
                        self._inflight_cv.notify_all()

    def close(self) -> None:
        """Stop accepting, answer what is still queued ("daemon stopped"), wait until every answer is written."""
        self._stop.set()
        try:
            self._sock.close()
        finally:
            try:
                self.path.unlink()
            except OSError:
                pass
        while True:
            try:
                self.requests.get_nowait().reply.put({"ok": False, "error": "daemon stopped"})
            except queue.Empty:
                break
        with self._inflight_cv:
            self._inflight_cv.wait_for(lambda: self._inflight == 0, timeout=self.CLOSE_WAIT_S)


def _fly_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fly", add_help=False, exit_on_error=False)
    p.add_argument("scenario", nargs="?")
    p.add_argument("--mode")
    p.add_argument("--duration", type=float)
    p.add_argument("--set", action="append", default=[], dest="overrides")
    return p


class Daemon:
    """The ``run`` daemon (module docstring).

    Args:
        opts: defaults of every flight (scenario, mode, url, lockstep, ...).
        control_path: the UNIX socket path.
    """

    def __init__(self, opts: FlyOptions, control_path: Path) -> None:
        self.opts = opts
        self.control_path = Path(control_path)
        self.link: MavLink | None = None
        self.state = "no-vehicle"
        self.flight: Flight | None = None
        self.last_summary: dict[str, Any] | None = None
        self._waiters: list[tuple[float, _Request]] = []
        self._pending_fly: FlyOptions | None = None
        self._quit = False
        self._reader = False
        self._texts = text_rate_limit()  # vehicle warnings while idle (as companion.flight)

    # -- replies -----------------------------------------------------------------------------

    def _status(self) -> dict[str, Any]:
        v = self.link.vehicle if self.link is not None else None
        return {
            "ok": True,
            "state": self.state,
            "phase": self.flight.sequencer.phase.value if self.flight is not None else None,
            "vehicle": None
            if v is None
            else {"sysid": v.sysid, "mode": v.mode_name, "armed": v.armed, "status": v.status_name},
            "last": None
            if self.last_summary is None
            else {k: self.last_summary.get(k) for k in ("scenario", "mode", "ok", "error", "exit_code")},
            "rejected": None if self.link is None else self.link.rejected_counts(),
        }

    def _handle(self, req: _Request) -> None:
        """A command between ticks (or while idle)."""
        try:
            words = shlex.split(req.line)
        except ValueError as exc:
            req.reply.put({"ok": False, "error": f"cannot parse {req.line!r}: {exc}"})
            return
        cmd, args = (words[0].lower(), words[1:]) if words else ("", [])
        flying = self.flight is not None
        if cmd == "status":
            req.reply.put(self._status())
        elif cmd == "fly":
            if flying or self._pending_fly is not None:
                req.reply.put({"ok": False, "error": "busy: a flight is running (land or wait first)"})
                return
            if self.link is None or self.link.vehicle is None:
                req.reply.put({"ok": False, "error": "no vehicle connected"})
                return
            try:
                ns = _fly_parser().parse_args(args)
                mode = self.opts.mode if ns.mode is None else OutputMode.parse(ns.mode)
                fo = replace(
                    self.opts,
                    scenario=ns.scenario or self.opts.scenario,
                    mode=mode,
                    duration=ns.duration if ns.duration is not None else self.opts.duration,
                    overrides=list(self.opts.overrides) + list(ns.overrides),
                    report=None,
                )
                load_setup(fo)  # validate now, answer with the error
            except (argparse.ArgumentError, ValueError, ScenarioError, SessionError) as exc:
                req.reply.put({"ok": False, "error": str(exc)})
                return
            self._pending_fly = fo
            req.reply.put({"ok": True, "flying": fo.scenario, "mode": fo.mode.value})
        elif cmd == "land":
            if not flying:
                req.reply.put({"ok": False, "error": "not flying"})
                return
            assert self.flight is not None
            self.flight.sequencer.request_land("land command")
            req.reply.put({"ok": True, "phase": self.flight.sequencer.phase.value})
        elif cmd == "stop":
            if not flying:
                req.reply.put({"ok": False, "error": "not flying"})
                return
            assert self.flight is not None
            self.flight.fail("stop command: stopped the offboard stream, the vehicle's failsafe takes over")
            req.reply.put({"ok": True})
        elif cmd == "wait":
            try:
                timeout = _seconds(args[0], "wait", 0.0, math.inf, lo_open=False) if args else math.inf
            except ValueError as exc:
                req.reply.put({"ok": False, "error": str(exc)})
                return
            if not flying and self._pending_fly is None:
                req.reply.put({"ok": True, "summary": self.last_summary})
            else:
                self._waiters.append((time.monotonic() + timeout, req))
        elif cmd == "stall":
            # Fault injection (issue 9, C11): block the control loop itself -- this call runs
            # between two ticks -- while the heartbeat and reader threads go on, so the vehicle
            # sees the set-point stream stop and nothing else.
            try:
                if len(args) != 1:
                    raise ValueError("stall: give the seconds to block the control loop, e.g. 'stall 2'")
                secs = _seconds(args[0], "stall", 0.0, MAX_STALL_S)
            except ValueError as exc:
                req.reply.put({"ok": False, "error": str(exc)})
                return
            req.reply.put({"ok": True, "stalled_s": secs, "flying": flying})
            console.warn(f"stall command: blocking the control loop for {secs:g} s")
            time.sleep(secs)
        elif cmd == "quit":
            if flying:
                req.reply.put({"ok": False, "error": "flying: land first"})
                return
            self._quit = True
            req.reply.put({"ok": True})
        else:
            req.reply.put(
                {"ok": False, "error": f"unknown command {cmd!r}; commands: status, fly, land, stop, wait, stall, quit"}
            )

    def _answer_waiters(self, done: bool) -> None:
        now = time.monotonic()
        keep = []
        for deadline, req in self._waiters:
            if done:
                req.reply.put({"ok": True, "summary": self.last_summary})
            elif now > deadline:
                req.reply.put({"ok": False, "error": "timeout: the flight is still running"})
            else:
                keep.append((deadline, req))
        self._waiters = keep

    def _drain(self, server: ControlServer) -> None:
        while True:
            try:
                req = server.requests.get_nowait()
            except queue.Empty:
                return
            self._handle(req)

    # -- the main loop -------------------------------------------------------------------------

    def serve(self, interrupt: Interrupt) -> int:
        """Run until ``quit``, Ctrl-C, or (``on_loss == "exit"``) a vehicle loss; returns the exit code."""
        server = ControlServer(self.control_path)
        console.info(f"control socket {self.control_path} (companion ctl --control {self.control_path} status)")
        recorder = None
        try:
            sc, airframe = load_setup(self.opts)
            recorder = open_recorder(self.opts.rerun, self.opts.recording_id, airframe)
            while not self._quit:
                if interrupt.count:
                    return EXIT_INTERRUPTED
                if self.link is None:
                    self.state = "no-vehicle"
                    self.link = self._connect(server, interrupt)
                    if self.link is None:
                        continue
                    self.state = "idle"
                self._idle_step(server)
                if self.link is not None and self.link.heartbeat_age() > self.opts.safety.heartbeat_timeout_s:
                    console.warn(
                        f"vehicle lost: no heartbeat for {self.opts.safety.heartbeat_timeout_s:g} s and no other "
                        "message from its autopilot either"
                    )
                    if self.opts.on_loss == "exit":
                        return EXIT_LINK_LOST
                    self._drop_link()
                    console.info("waiting for the vehicle to come back")
                    continue
                if self._pending_fly is not None:
                    code = self._fly(self._pending_fly, server, interrupt, recorder)
                    self._pending_fly = None
                    # The daemon lives for many flights: give the heap a flight freed back
                    # to the OS, or glibc keeps it and RSS creeps up (companion.memory).
                    release_free_heap()
                    if code == EXIT_INTERRUPTED:
                        return code
                    if code == EXIT_LINK_LOST and self._vehicle_lost():
                        if self.opts.on_loss == "exit":
                            return code
                        self._drop_link()
                        console.info("waiting for the vehicle to come back")
                    elif code == EXIT_LINK_LOST:
                        console.info("the vehicle is still heard (stale state, not a lost vehicle): link kept")
            return EXIT_OK
        finally:
            for _, req in self._waiters:
                req.reply.put({"ok": False, "error": "daemon stopped"})
            server.close()
            self._drop_link()
            if recorder is not None:
                recorder.close()

    def _vehicle_lost(self) -> bool:
        """After a flight that ended with exit code 3: was the vehicle lost, or only its state stream (C13)?"""
        last = self.last_summary or {}
        if last.get("lost") == "vehicle":
            return True
        link = self.link
        if last.get("lost") == "state" and link is not None:
            return link.heartbeat_age() > self.opts.safety.heartbeat_timeout_s
        return True  # e.g. the streams could not be set up: start over

    def _drop_link(self) -> None:
        if self.link is not None:
            self.link.close()
        self.link = None
        self._reader = False
        self.state = "no-vehicle"

    def _connect(self, server: ControlServer, interrupt: Interrupt) -> MavLink | None:
        deadline = time.monotonic() + 1.0
        try:
            link = connect(self.opts.url, 1.0, interrupt, signing=self.opts.signing)
        except LinkError as exc:
            if interrupt.count:
                return None
            if "no vehicle heartbeat" not in str(exc):
                raise
            while time.monotonic() < deadline:
                time.sleep(0.01)
            self._drain(server)
            self._answer_waiters(done=False)
            return None
        if not self.opts.lockstep:
            link.start_reader()
            self._reader = True
        return link

    def _idle_step(self, server: ControlServer) -> None:
        assert self.link is not None
        if self._reader:
            time.sleep(0.05)
        else:
            self.link.pump(timeout=0.05)
        for ev in self.link.drain_events():
            if ev.kind == "text" and ev.severity <= M.MAV_SEVERITY_WARNING and self._texts.allow(ev.received):
                held = self._texts.take_held()
                console.warn(f"vehicle says {ev.describe()}" + (f" ({held} more not shown)" if held else ""))
        self._drain(server)
        self._answer_waiters(done=False)

    def _fly(self, fo: FlyOptions, server: ControlServer, interrupt: Interrupt, recorder: Any) -> int:
        assert self.link is not None
        self.state = "flying"
        sc, airframe = load_setup(fo)

        def on_flight(flight: Flight) -> None:
            self.flight = flight

        def on_tick(_out: TickOutput) -> None:
            self._drain(server)
            self._answer_waiters(done=False)

        try:
            summary = fly_mission(
                self.link,
                sc,
                airframe,
                fo,
                interrupt,
                recorder,
                reader_running=self._reader,
                on_tick=on_tick,
                on_flight=on_flight,
            )
        except SessionError as exc:
            console.error(str(exc))
            summary = {
                "ok": False,
                "error": str(exc),
                "exit_code": exc.exit_code,
                "scenario": sc.name,
                "mode": fo.mode.value,
            }
        finally:
            self.flight = None
            self.state = "idle"
        self.last_summary = summary
        self._answer_waiters(done=True)
        return int(summary.get("exit_code", 1))


MAX_STALL_S = 30.0  # s, the longest ``stall`` (a test hook, not a way to hang the daemon)


def _seconds(text: str, what: str, lo: float, hi: float, lo_open: bool = True) -> float:
    """``text`` as seconds in ``(lo, hi]`` (``[lo, hi]`` if not ``lo_open``; ``hi`` may be inf),
    or ValueError naming ``what``."""
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{what}: {text!r} is not a number of seconds") from None
    if not ((v > lo if lo_open else v >= lo) and v <= hi):
        raise ValueError(f"{what}: {text} s is outside {'(' if lo_open else '['}{lo:g}, {hi:g}] s")
    return v


def ctl(path: Path, words: list[str], timeout: float = 3600.0) -> dict[str, Any]:
    """Send one command line to a running daemon and return its JSON answer."""
    line = " ".join(shlex.quote(w) for w in words)
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout)
            s.connect(str(path))
            s.sendall((line + "\n").encode())
            f = s.makefile("rb")
            raw = f.readline()
    except FileNotFoundError:
        raise SessionError(f"--control {path}: no daemon there (start one with 'companion run')") from None
    except ConnectionRefusedError:
        raise SessionError(f"--control {path}: no daemon is listening there (stale socket file?)") from None
    except TimeoutError:
        raise SessionError(f"--control {path}: no answer within {timeout:g} s") from None
    if not raw:
        raise SessionError(f"--control {path}: the daemon closed the connection")
    return json.loads(raw.decode())
