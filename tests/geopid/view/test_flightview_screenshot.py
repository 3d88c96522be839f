"""Headless screenshot of the native viewer showing a saved flight.

Needs Vulkan (Debian ``mesa-vulkan-drivers``; lavapipe renders on the CPU).
The PNGs are kept as test artifacts in ``artifacts/flightview/`` (gitignored).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from geopid import so3
from geopid.view import ControlSample, FlightRecorder, VehicleSample
from geopid.view import entities as E
from geopid.view.blueprint import PLOT_VIEWS, VIEW_3D_NAME
from geopid.view.screenshot import HeadlessViewer, screenshot_recordings
from tests.helpers.rerun import check_screenshot, colour_mask, quat_yaw

ROOT = Path(__file__).resolve().parents[3]
ARTIFACTS = ROOT / "artifacts" / "flightview"
W = 2 * math.pi / 10.0
H = 0.01


def desired(t: float) -> np.ndarray:
    return np.array([math.cos(W * t), math.sin(W * t), -2.0 - 0.2 * t])


def fly(vehicle: FlightRecorder, companion: FlightRecorder, seconds: float = 10.0) -> None:
    """The helix; the vehicle trails the reference by 0.5 s on a 30 % wider circle so
    that the ghost and the body, and the two paths, are apart in the picture. Fed in
    paced chunks like a live flight."""
    with vehicle, companion:
        vehicle.event("armed", t=0.0)
        companion.event("switched to OFFBOARD", t=0.0)
        for k in range(int(round(seconds / H))):
            t = k * H
            p = desired(max(t - 0.5, 0.0)) * np.array([1.3, 1.3, 1.0])  # outside the reference
            # yaw along the path, then 0.15 rad of roll so that the body is visibly not level
            q = so3.quat_multiply(quat_yaw(W * t + math.pi / 2), np.array([math.cos(0.075), math.sin(0.075), 0.0, 0.0]))
            motors = 0.45 + 0.1 * np.sin(2 * t + np.arange(4))
            vehicle.record(VehicleSample(t, p, q, [0, 0, -0.2], [0.0, 0.0, W], motors))
            companion.record(
                ControlSample(
                    t,
                    desired(t),
                    quat_yaw(W * t + math.pi / 2),
                    8.6,
                    0.2,
                    float(np.linalg.norm(p - desired(t))),
                    [0.1, -0.06, 0.04],
                    42.6 + 3 * math.sin(t),
                    F_I=[0.2, -0.1, 0.05],
                    motor_commands=motors,
                )
            )
            if k % 100 == 99:
                time.sleep(0.05)
        companion.event("landed", "WARN")


def record_flight(out: Path) -> list[Path]:
    """10 s of the helix saved by a vehicle and a companion recorder (one recording id)."""
    spec = f"save:{out}/{{role}}.rrd"
    fly(
        FlightRecorder(spec, recording_id="shot", role="vehicle", batch_period_s=0.02, announce=None),
        FlightRecorder(spec, recording_id="shot", role="companion", batch_period_s=0.02, announce=None),
    )
    return [out / "vehicle.rrd", out / "companion.rrd"]


def test_headless_viewer_shows_the_flight_without_view_errors(tmp_path):
    files = record_flight(tmp_path)
    png = ARTIFACTS / "flight.png"
    res = screenshot_recordings(files, png, view_shots=[VIEW_3D_NAME])

    # One recording made of both files, the whole flight on the sim_time timeline.
    assert len(res.store_ids) == 1 and res.store_ids[0].endswith(":shot")
    assert res.timeline_range_s == (0.0, 9.99)
    assert res.viewer_version == "0.41.0"

    # Every view of our blueprint is there, visible, and reports nothing wrong; a full-HD window.
    view3d = check_screenshot(res, png)
    h, w = view3d.shape[:2]
    # The desired path (cyan): a whole turn of the helix, i.e. every past segment is drawn,
    # not only the last one (the blueprint's visible-time-range override on the paths).
    ys, xs = np.nonzero(colour_mask(view3d, E.C_DESIRED[:3]))
    assert len(xs) > 500, len(xs)
    assert xs.max() - xs.min() > 0.2 * w and ys.max() - ys.min() > 0.2 * h
    # The vehicle's frame and flown path (orange) and the rotor discs (green/blue) are drawn.
    assert colour_mask(view3d, E.C_FRAME[:3]).sum() > 300
    assert colour_mask(view3d, E.C_CCW[:3]).sum() > 30 and colour_mask(view3d, E.C_CW[:3]).sum() > 30


def test_both_recorders_stream_live_into_one_viewer():
    """The vehicle uses ``spawn`` (rerun reuses the viewer already on the port), the
    companion ``connect``: the viewer shows one recording with both halves."""
    with HeadlessViewer() as viewer:
        fly(
            FlightRecorder(f"spawn:{viewer.port}", recording_id="live", role="vehicle", announce=None),
            FlightRecorder(f"connect:{viewer.port}", recording_id="live", role="companion", announce=None),
            seconds=3.0,
        )
        store_id, t0, t1 = viewer.wait_for_timeline(min_end_s=2.99)
        assert store_id == "Recording:geopid:live" and (t0, t1) == (0.0, 2.99)
        schema = viewer.client.get_recording_schema(store_id, paths_only=True)
        paths = {e.entity_path for e in schema.entities}
        assert {"/" + E.VEHICLE, "/" + E.DESIRED, "/" + E.PLOT_ATT_ERR, "/" + E.PLOT_BODY_RATE} <= paths
        res = viewer.screenshot(ARTIFACTS / "live.png")
        assert res.view_problems == []
        assert len(res.views) == 2 + len(PLOT_VIEWS)
