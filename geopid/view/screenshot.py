"""Headless screenshots of the native rerun viewer showing saved recordings.

Used by the tests (an artifact under ``artifacts/``) and by anyone who wants a
picture of a flight without a display::

    python -m geopid.view.screenshot out/run.vehicle.rrd out/run.companion.rrd -o shot.png

Needs a Vulkan driver: on Debian ``apt-get install mesa-vulkan-drivers``
(lavapipe, a CPU rasterizer); ``WGPU_BACKEND=vulkan`` is set for the viewer.
The viewer runs at 1920x1080 and is driven with
``rerun.experimental.ViewerClient`` (rerun 0.41): ``spawn(headless=True)``,
``open``, ``set_time``, ``take_screenshot``, ``get_state`` (views and their
error reports) and ``get_logs``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from geopid.view.entities import TIMELINE
from geopid.view.sinks import find_rerun_executable, pick_free_port

# Warnings a CPU rasterizer always produces; they say nothing about our views.
BENIGN_LOG_PARTS = ("Software rasterizer detected",)


@dataclass
class ViewReportSummary:
    """One view of the blueprint and what it reported (empty ``problems`` = healthy)."""

    name: str
    view_class: str
    origin: str
    visible: bool
    problems: list[str]


@dataclass
class ScreenshotResult:
    """What the viewer showed.

    Attributes:
        png: path of the full-window PNG.
        view_pngs: view name -> PNG of that view alone (for ``view_shots``).
        views: every view of the active blueprint with its reports.
        log_problems: WARN/ERROR lines the viewer logged (benign ones removed).
        timeline_range_s: (start, end) of ``sim_time`` in the recording (s).
        store_ids: recordings the viewer opened.
        viewer_version: the viewer's version string.
    """

    png: Path
    view_pngs: dict[str, Path] = field(default_factory=dict)
    views: list[ViewReportSummary] = field(default_factory=list)
    log_problems: list[str] = field(default_factory=list)
    timeline_range_s: tuple[float, float] | None = None
    store_ids: list[str] = field(default_factory=list)
    viewer_version: str | None = None

    @property
    def view_problems(self) -> list[str]:
        """Every view report, as ``'view: severity: summary'`` lines."""
        return [f"{v.name}: {p}" for v in self.views for p in v.problems]


T = TypeVar("T")


def _wait(fn: Callable[[], T | None], what: str, timeout_s: float, poll_s: float = 0.2) -> T:
    """Poll ``fn`` every ``poll_s`` (s) until it returns something truthy; that value.

    Raises:
        TimeoutError: nothing truthy within ``timeout_s`` (s); names the last error ``fn`` raised.
    """
    deadline = time.monotonic() + timeout_s
    last: BaseException | None = None
    while time.monotonic() < deadline:
        try:
            out = fn()
            if out:
                return out
        except Exception as err:  # the viewer is still starting
            last = err
        time.sleep(poll_s)
    raise TimeoutError(
        f"headless viewer: timed out after {timeout_s} s waiting for {what}"
        + (f" (last error: {last})" if last else "")
    )


class HeadlessViewer:
    """A native rerun viewer without a window, driven over its control API.

    Use as a context manager; it quits the viewer on exit. Recorders stream into
    it live with the sink ``spawn:PORT`` (rerun reuses a viewer already listening
    there) or ``connect:PORT``; saved files are loaded with :meth:`open`.

    Args:
        port: gRPC port of the viewer (None: a free one).
        timeout_s: bound on each wait for the viewer (s).
        rerun_exe: viewer binary (default: found on PATH or beside python).

    Raises (on enter):
        FileNotFoundError: no viewer binary.
        TimeoutError: the viewer did not answer; the message carries the hint
            about Vulkan (``mesa-vulkan-drivers``).
    """

    def __init__(self, port: int | None = None, *, timeout_s: float = 60.0, rerun_exe: str | None = None) -> None:
        self.port = port or pick_free_port()
        self.timeout_s = float(timeout_s)
        self.exe = rerun_exe or find_rerun_executable()
        if self.exe is None:
            raise FileNotFoundError("the 'rerun' viewer binary was not found on PATH nor beside python")
        self.client: Any = None
        self.viewer_version: str | None = None

    @property
    def url(self) -> str:
        """gRPC URL of the viewer (``connect:`` sink form)."""
        return f"rerun+http://127.0.0.1:{self.port}/proxy"

    def __enter__(self) -> HeadlessViewer:
        from rerun.experimental import ViewerClient

        # The spawned viewer inherits our environment: set the backend for the spawn only.
        saved = os.environ.get("WGPU_BACKEND")
        os.environ["WGPU_BACKEND"] = saved or "vulkan"
        try:
            self.client = ViewerClient.spawn(
                headless=True, port=self.port, hide_welcome_screen=True, executable_path=self.exe
            )
        finally:
            if saved is None:
                os.environ.pop("WGPU_BACKEND", None)
        try:
            state = _wait(
                self.client.get_state,
                "the viewer to answer (is a Vulkan driver installed? Debian: apt-get install mesa-vulkan-drivers)",
                self.timeout_s,
            )
        except BaseException:
            self.close()
            raise
        self.viewer_version = state.viewer_version
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Quit the viewer (idempotent)."""
        client, self.client = self.client, None
        if client is not None:
            client.quit()

    def open(self, paths: Sequence[str | Path]) -> list[str]:
        """Load .rrd files; returns the store ids (files of one flight share one)."""
        files = [Path(p).resolve() for p in paths]
        if not files:
            raise ValueError("give at least one .rrd file")
        for f in files:
            if not f.is_file():
                raise FileNotFoundError(f"no recording at {f}")
        return sorted(set(self.client.open([str(f) for f in files]).store_ids))

    def wait_for_timeline(self, min_end_s: float | None = None) -> tuple[str, float, float]:
        """Wait until a recording has ``sim_time`` data (reaching ``min_end_s`` if given).

        Returns:
            (store id, first time (s), last time (s)).
        """

        def ready() -> tuple[str, float, float] | None:
            st = self.client.get_state()
            if st.loading:
                return None
            for rec in st.recordings:
                for tl in rec.timelines:
                    if (
                        tl.name == TIMELINE
                        and tl.end is not None
                        and (min_end_s is None or tl.end / 1e9 >= min_end_s - 1e-9)
                    ):
                        return rec.store_id, tl.start / 1e9, tl.end / 1e9
            return None

        try:
            return _wait(ready, f"a recording with a {TIMELINE!r} timeline", self.timeout_s)
        except TimeoutError as err:
            logs = "\n".join(f"{e.level} {e.target}: {e.message}" for e in self.client.get_logs())
            raise TimeoutError(f"{err}\nviewer log:\n{logs}") from None

    def screenshot(
        self,
        out_png: str | Path,
        *,
        time_s: float | None = None,
        view_shots: Sequence[str] = (),
        hide_side_panels: bool = True,
        settle_s: float = 1.5,
    ) -> ScreenshotResult:
        """Put the cursor at ``time_s`` (None: the end), paint, and save PNGs.

        Args:
            out_png: full-window PNG (parent dirs are created).
            time_s: sim time to show (s).
            view_shots: names of views to also capture alone (``<out>.<view>.png``).
            hide_side_panels: collapse the blueprint and selection panels first.
            settle_s: time given to the viewer to paint (lavapipe is slow) (s).
        """
        out = Path(out_png).resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        store_id, t0, t1 = self.wait_for_timeline()
        result = ScreenshotResult(png=out, viewer_version=self.viewer_version, timeline_range_s=(t0, t1))
        result.store_ids = [r.store_id for r in self.client.get_state().recordings]
        self.client.set_time(TIMELINE, duration=t1 if time_s is None else float(time_s), play_state="paused")
        if hide_side_panels:
            for cmd in ("ui.toggle_blueprint_panel", "ui.toggle_selection_panel"):
                self.client.run_command(cmd)
        time.sleep(settle_s)
        out.write_bytes(self.client.take_screenshot())
        state = self.client.get_state()
        result.views = [
            ViewReportSummary(
                name=v.name,
                view_class=v.view_class,
                origin=v.origin,
                visible=v.visible,
                problems=[f"{r.severity}: {r.summary}" + (f" ({r.details})" if r.details else "") for r in v.reports],
            )
            for v in state.views
        ]
        by_name = {v.name: v for v in state.views}
        for name in view_shots:
            if name not in by_name:
                raise ValueError(f"no view named {name!r}; views: {sorted(by_name)}")
            safe = "".join(c if c.isalnum() else "_" for c in name).strip("_")
            p = out.with_name(f"{out.stem}.{safe}.png")
            p.write_bytes(self.client.take_screenshot(view_id=by_name[name].view_id))
            result.view_pngs[name] = p
        result.log_problems = [
            f"{e.level} {e.target}: {e.message}"
            for e in self.client.get_logs()
            if e.level in ("WARN", "ERROR") and not any(b in e.message for b in BENIGN_LOG_PARTS)
        ]
        return result


def screenshot_recordings(
    paths: Sequence[str | Path],
    out_png: str | Path,
    *,
    time_s: float | None = None,
    view_shots: Sequence[str] = (),
    hide_side_panels: bool = True,
    settle_s: float = 1.5,
    timeout_s: float = 60.0,
    rerun_exe: str | None = None,
) -> ScreenshotResult:
    """Open ``.rrd`` files in a headless native viewer and save a screenshot.

    Files with the same application and recording id (the vehicle's and the
    companion's of one flight) are shown as one recording. Arguments as
    :class:`HeadlessViewer` and :meth:`HeadlessViewer.screenshot`.

    Raises:
        FileNotFoundError: a file or the viewer binary is missing.
        TimeoutError: the viewer did not start or load (message has its log).
    """
    with HeadlessViewer(timeout_s=timeout_s, rerun_exe=rerun_exe) as viewer:
        viewer.open(paths)
        return viewer.screenshot(
            out_png, time_s=time_s, view_shots=view_shots, hide_side_panels=hide_side_panels, settle_s=settle_s
        )


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``python -m geopid.view.screenshot FILE.rrd [...] -o OUT.png [--time S]``."""
    ap = argparse.ArgumentParser(prog="python -m geopid.view.screenshot", description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", help=".rrd files of one flight")
    ap.add_argument("-o", "--out", default="artifacts/geopid.view.png", help="PNG to write")
    ap.add_argument("--time", type=float, default=None, help="sim time (s) to show; default: the end")
    args = ap.parse_args(argv)
    res = screenshot_recordings(args.files, args.out, time_s=args.time)
    print(f"wrote {res.png} (sim_time {res.timeline_range_s}, viewer {res.viewer_version})")
    for line in res.view_problems + res.log_problems:
        print("problem:", line, file=sys.stderr)
    return 1 if res.view_problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
