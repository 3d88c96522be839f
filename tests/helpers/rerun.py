"""Reading flight-view recordings and screenshots back, for the geopid.view tests.

Shared by ``test_flightview.py`` (synthetic flights recorded in-process),
``test_rerun_flight.py`` (a real two-process flight), ``tests/system/test_demo.py`` and
``test_flightview_screenshot.py`` (the headless native viewer).
Recordings are read with ``rerun.chunk.RrdReader``; times are the ``sim_time``
timeline in seconds.
"""

from __future__ import annotations

import math
import os
import subprocess
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from geopid.view import entities as E
from geopid.view.blueprint import EVENTS_VIEW_NAME, PLOT_VIEWS, VIEW_3D_NAME
from geopid.view.sinks import find_rerun_executable

RERUN = find_rerun_executable()


def quat_yaw(psi: float) -> np.ndarray:
    """Quaternion ``w, x, y, z`` of a pure yaw ``psi`` (rad) about body z (NED down)."""
    return np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])


def read_rrd(path: Path) -> dict[str, Any]:
    """One .rrd file, per temporal entity path (``"/" + entity``): ``rows`` (row count),
    ``times`` (sorted sim times, s), ``t_min`` / ``t_max`` (s) and ``batches`` (its record
    batches); also ``static`` (the static entities), ``recordings``, ``blueprints`` and the
    ``reader`` itself."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    rows: dict[str, int] = defaultdict(int)
    times: dict[str, list[float]] = defaultdict(list)
    batches: dict[str, list] = defaultdict(list)
    static: set[str] = set()
    for chunk in reader.stream().collect().stream():
        ent = chunk.entity_path
        if chunk.is_static:
            static.add(ent)
            continue
        rb = chunk.to_record_batch()
        batches[ent].append(rb)
        rows[ent] += chunk.num_rows
        if E.TIMELINE in rb.schema.names:
            times[ent].extend(np.array(rb.column(E.TIMELINE).cast("int64").to_numpy()) / 1e9)
    sorted_times = {k: np.sort(np.asarray(v)) for k, v in times.items()}
    return {
        "reader": reader,
        "rows": dict(rows),
        "times": sorted_times,
        "t_min": {k: float(v[0]) for k, v in sorted_times.items() if len(v)},
        "t_max": {k: float(v[-1]) for k, v in sorted_times.items() if len(v)},
        "batches": batches,
        "static": static,
        "recordings": reader.recordings(),
        "blueprints": reader.blueprints(),
    }


def column(data: dict[str, Any], entity: str, component: str) -> tuple[np.ndarray, list]:
    """(sim times (s), values) of one component of ``entity`` (without the leading ``/``), in time order."""
    ts, vals = [], []
    for rb in data["batches"]["/" + entity]:
        if component in rb.schema.names:
            ts.extend(np.array(rb.column(E.TIMELINE).cast("int64").to_numpy()) / 1e9)
            vals.extend(rb.column(component).to_pylist())
    order = np.argsort(ts, kind="stable")
    return np.asarray(ts)[order], [vals[i] for i in order]


def events(data: dict[str, Any], role: str) -> list[tuple[float, str, str]]:
    """(t, level, text) of the ``events/<role>`` TextLog, in time order."""
    ts, text = column(data, E.events_path(role), "TextLog:text")
    _, level = column(data, E.events_path(role), "TextLog:level")
    return [(float(t), lv[0], tx[0]) for t, lv, tx in zip(ts, level, text)]


def blueprint_views(reader: Any) -> dict[str, tuple[str, str]]:
    """Blueprint view display name -> (class, origin)."""
    (bp,) = reader.blueprints()
    out = {}
    for chunk in reader.stream(store=bp).collect().stream():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in rb.schema.names:
            name = rb.column("ViewBlueprint:display_name").to_pylist()[0][0]
            cls = rb.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
            origin = rb.column("ViewBlueprint:space_origin").to_pylist()[0][0]
            out[name] = (cls, origin)
    return out


def rrd_verify(*paths: Path) -> subprocess.CompletedProcess:
    """``rerun rrd verify PATHS`` (text output captured; 120 s at most)."""
    env = dict(os.environ, RERUN_APP_ONLY="true")
    return subprocess.run(
        [RERUN, "rrd", "verify", *map(str, paths)], capture_output=True, text=True, timeout=120, env=env
    )


def wait_for_text(path: Path, text: str, proc: subprocess.Popen[Any], timeout: float = 240.0) -> None:
    """Wait until ``text`` appears in the file ``path`` (a child's stderr); fail if the child ends first.

    ``timeout`` in seconds of wall time; the file is polled every 50 ms.
    """
    deadline = time.monotonic() + timeout
    while text not in path.read_text(errors="replace"):
        if proc.poll() is not None:
            raise AssertionError(f"exited ({proc.returncode}) before {text!r}:\n{path.read_text()[-3000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {text!r} within {timeout:g} s:\n{path.read_text()[-3000:]}")
        time.sleep(0.05)


def colour_mask(img: np.ndarray, rgb: tuple[int, ...], tol: int = 40) -> np.ndarray:
    """Where ``img`` (H, W, 3+) is within ``tol`` of the colour ``rgb`` (its first three channels)."""
    return np.all(np.abs(img[..., :3].astype(int) - np.array(rgb[:3])) < tol, axis=-1)


def check_screenshot(res: Any, png: Path) -> np.ndarray:
    """Assert what every screenshot of our blueprint must show; returns the 3D view's RGB pixels.

    ``res``: the ``geopid.view.screenshot`` result of the shot saved at ``png``. Every view of
    the blueprint is there and visible, no view and no viewer log line reports an error, the
    full window is 1920 x 1080 and the 3D view is the large one.
    """
    from PIL import Image

    assert {v.name for v in res.views} == {VIEW_3D_NAME, EVENTS_VIEW_NAME, *(n for n, _ in PLOT_VIEWS)}
    assert all(v.visible for v in res.views)
    assert res.view_problems == []
    assert not [line for line in res.log_problems if line.startswith("ERROR")], res.log_problems
    full = np.asarray(Image.open(png).convert("RGB"))
    assert full.shape == (1080, 1920, 3)
    view3d = np.asarray(Image.open(res.view_pngs[VIEW_3D_NAME]).convert("RGB"))
    h, w = view3d.shape[:2]
    assert w > 700 and h > 500  # the 3D view is the large one
    return view3d
