"""The viewer layout, sent from code with every recording.

Layout: the 3D world view large on the left; beside it a grid of time-series
views (attitude error, angular velocity, position error, velocity, torque,
integrator, thrust, motors), two per row; the event log across the bottom.

The path entities are logged as short segments; their override keeps every
past segment visible (``-inf .. cursor``) while the vehicle, ghost and arrows
stay latest-at.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from geopid.view import entities as E

# (view name, entity subtree) per time-series view, in layout order: two per row.
PLOT_VIEWS: tuple[tuple[str, str], ...] = (
    ("Attitude error [deg]", "plots/attitude"),
    ("Angular velocity [rad/s]", "plots/rates"),
    ("Position error [m]", "plots/position"),
    ("Velocity NED [m/s]", "plots/velocity"),
    ("Torque [N m]", "plots/torque"),
    ("Integrator F_I", "plots/integrator"),
    ("Thrust [N]", "plots/thrust"),
    ("Motors [0..1], saturation", "plots/motors"),
)

VIEW_3D_NAME = "Flight (NED)"
EVENTS_VIEW_NAME = "Events"


def _path_history() -> rrb.VisibleTimeRanges:
    return rrb.VisibleTimeRanges(
        [
            rrb.VisibleTimeRange(
                E.TIMELINE,
                start=rrb.TimeRangeBoundary.infinite(),
                end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
            )
        ]
    )


def make_blueprint(
    *,
    eye_position: Sequence[float] = (-3.0, -3.5, -5.0),
    look_target: Sequence[float] = (0.0, 0.0, -3.0),
    plot_window_s: float | None = None,
    collapse_panels: bool = False,
) -> rrb.Blueprint:
    """The flight-view blueprint.

    Args:
        eye_position: (3,) initial camera position, world NED (m) (above ground is z < 0).
        look_target: (3,) point the camera orbits, world NED (m).
        plot_window_s: show only the last this-many seconds in the plots (None: whole flight).
        collapse_panels: hide the side/time panels (screenshots).
    """
    if len(eye_position) != 3 or len(look_target) != 3:
        raise ValueError("eye_position and look_target must be 3-vectors (m, NED)")
    view3d = rrb.Spatial3DView(
        origin=E.WORLD,
        name=VIEW_3D_NAME,
        contents=["$origin/**"],
        line_grid=rrb.archetypes.LineGrid3D(visible=False),  # our own grid lies on NED z = 0
        eye_controls=rrb.archetypes.EyeControls3D(
            position=list(map(float, eye_position)),
            look_target=list(map(float, look_target)),
            eye_up=[0.0, 0.0, -1.0],  # NED: up is -z
        ),
        overrides={E.PATH_FLOWN: _path_history(), E.PATH_DESIRED: _path_history()},
    )
    time_ranges = None
    if plot_window_s is not None:
        if not plot_window_s > 0:
            raise ValueError(f"plot_window_s must be > 0, got {plot_window_s}")
        time_ranges = [
            rrb.VisibleTimeRange(
                E.TIMELINE,
                start=rrb.TimeRangeBoundary.cursor_relative(seconds=-float(plot_window_s)),
                end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
            )
        ]
    plots = [
        rrb.TimeSeriesView(origin=origin, name=name, time_ranges=time_ranges, plot_legend=rrb.Corner2D.LeftTop)
        for name, origin in PLOT_VIEWS
    ]
    rows = [rrb.Horizontal(*plots[i : i + 2]) for i in range(0, len(plots), 2)]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(view3d, rrb.Vertical(*rows), column_shares=[3, 2]),
            rrb.TextLogView(origin=E.EVENTS, name=EVENTS_VIEW_NAME),
            row_shares=[5, 1],
        ),
        rrb.TimePanel(timeline=E.TIMELINE),
        collapse_panels=collapse_panels,
    )
