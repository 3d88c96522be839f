"""Reference trajectories: analytic derivatives against finite differences, ARCHITECTURE.md section 8 helix, wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.reference import (
    FigureEight,
    Helix,
    Hover,
    Reference,
    ReferenceSample,
    Spin,
    Step,
    Waypoints,
    make_reference,
    smooth_blend,
)
from geopid.scenario import load_scenario

FIELDS = ("position", "velocity", "acceleration", "jerk", "snap")


def _unwrap_diff(a: float, b: float) -> float:
    d = math.fmod(a - b + math.pi, 2 * math.pi)
    if d < 0:
        d += 2 * math.pi
    return d - math.pi


def check_derivatives(ref: Reference, times: np.ndarray, h: float = 1e-4, rtol: float = 1e-5) -> None:
    """Each analytic derivative equals the central difference of the one below it (O(h^2))."""
    for t in times:
        lo, mid, hi = ref.sample(t - h), ref.sample(t), ref.sample(t + h)
        for k in range(4):
            num = (getattr(hi, FIELDS[k]) - getattr(lo, FIELDS[k])) / (2 * h)
            ana = getattr(mid, FIELDS[k + 1])
            scale = 1.0 + float(np.max(np.abs(ana)))
            assert np.allclose(num, ana, atol=rtol * scale * 10, rtol=rtol), (
                type(ref).__name__,
                t,
                FIELDS[k + 1],
                num,
                ana,
            )
        dyaw = _unwrap_diff(hi.yaw, lo.yaw) / (2 * h)
        assert dyaw == pytest.approx(mid.yaw_rate, rel=rtol, abs=rtol * 10), (type(ref).__name__, t, "yaw_rate")
        dyr = (hi.yaw_rate - lo.yaw_rate) / (2 * h)
        assert dyr == pytest.approx(mid.yaw_acc, rel=1e-4, abs=1e-4), (type(ref).__name__, t, "yaw_acc")
        assert -math.pi < mid.yaw <= math.pi


TIMES = np.linspace(0.013, 29.7, 41)


@pytest.mark.parametrize(
    "ref",
    [
        Helix(1.0, 10.0, 0.2, -2.0),
        Helix(1.5, 7.0, -0.1, -3.0, heading="fixed", yaw=0.3),
        Hover((1.0, 2.0, -3.0), 0.5),
        Spin((0.0, 0.0, -2.0), 3.0, 2.5),
        Step((0, 0, -2), 0.0, (1.0, -2.0, -1.0), 2.0, 5.0, 1.5),
        FigureEight((0.5, 0, -2), 2.0, 12.0),
        FigureEight((0.5, 0, -2), 2.0, 6.0, heading="fixed", yaw=1.0),
        Waypoints([(0, 0, -2), (2, 0, -2, 1.0), (2, 3, -3), (0, 0, -2, -3.0)], speed=1.0, hold_time=0.5),
    ],
    ids=lambda r: type(r).__name__,
)
def test_analytic_derivatives_match_finite_differences(ref: Reference) -> None:
    check_derivatives(ref, TIMES)
    if isinstance(ref, Step):  # through the blend, where the derivatives are large
        check_derivatives(ref, np.linspace(5.01, 6.49, 31))
    if isinstance(ref, Waypoints):
        check_derivatives(ref, np.linspace(0.51, ref.end_time + 1.0, 61))


def test_helix_is_design_section_8() -> None:
    ref = make_reference(load_scenario("paper-helix").reference)
    w = 2 * math.pi / 10.0
    for t in (0.0, 1.3, 7.77, 25.0):
        s = ref.sample(t)
        z0 = load_scenario("paper-helix").reference.z0
        assert np.allclose(s.position, (math.cos(w * t), math.sin(w * t), z0 - 0.2 * t))
        expect = math.atan2(math.sin(w * t + math.pi / 2), math.cos(w * t + math.pi / 2))
        assert s.yaw == pytest.approx(expect) and s.yaw_rate == pytest.approx(w) and s.yaw_acc == 0.0
        # heading tangent to the path (horizontal velocity direction)
        assert math.atan2(s.velocity[1], s.velocity[0]) == pytest.approx(expect)
    # NED: climbing means z decreasing
    assert ref.sample(1.0).velocity[2] == pytest.approx(-0.2)


def test_yaw_wraps_to_minus_pi_pi() -> None:
    # psi_d = w t + pi/2 reaches pi at t = 2.5 s: wrapped to (-pi, pi], pi itself is kept
    ref = Helix(1.0, 10.0, 0.2, -2.0)
    assert ref.sample(2.5).yaw == pytest.approx(math.pi)
    assert ref.sample(2.5 + 1e-6).yaw == pytest.approx(-math.pi, abs=1e-5)
    ys = [Spin(yaw=0.0, spin_rate=3.0).sample(t).yaw for t in np.linspace(0, 20, 2001)]
    assert max(ys) <= math.pi and min(ys) > -math.pi and min(ys) < -3.0 and max(ys) > 3.0


def test_smooth_blend_is_c4_and_monotone() -> None:
    assert smooth_blend(0.0) == (0.0,) * 5 and smooth_blend(1.0) == (1.0, 0, 0, 0, 0)
    for tau in (1e-9, 1 - 1e-9):  # derivatives 1..4 -> 0 at both ends (continuous with the constants)
        assert all(abs(d) < 1e-4 for d in smooth_blend(tau)[1:]), smooth_blend(tau)
    xs = np.linspace(0, 1, 1001)
    s = np.array([smooth_blend(x)[0] for x in xs])
    assert np.all(np.diff(s) >= 0) and smooth_blend(0.5)[0] == pytest.approx(0.5)


def test_step_endpoints() -> None:
    ref = Step((0, 0, -2), 0.2, (1.0, 2.0, -1.0), math.pi / 2, 5.0, 1.5)
    assert np.allclose(ref.sample(4.99).position, (0, 0, -2)) and ref.sample(4.99).yaw == pytest.approx(0.2)
    end = ref.sample(6.6)
    assert np.allclose(end.position, (1, 2, -3)) and end.yaw == pytest.approx(0.2 + math.pi / 2)
    assert np.allclose(end.velocity, 0) and np.allclose(end.snap, 0)


def test_waypoints_visit_each_point_and_turn_the_short_way() -> None:
    wps = [(0, 0, -2, 3.0), (3, 0, -2, -3.0), (3, 4, -2)]
    ref = Waypoints(wps, speed=1.5, hold_time=1.0)
    # segment 0: 3 m at 1.5 m/s = 2 s (yaw turns 2pi - 6 = 0.28 rad, the short way)
    assert ref.durations[0] == pytest.approx(2.0) and ref.dyaws[0] == pytest.approx(2 * math.pi - 6.0)
    assert ref.durations[1] == pytest.approx(4 / 1.5)
    t_arrive0 = ref.starts[0] + ref.durations[0]
    s = ref.sample(t_arrive0 + 0.5)
    assert np.allclose(s.position, (3, 0, -2)) and s.yaw == pytest.approx(-3.0)
    assert np.allclose(ref.sample(ref.end_time + 5).position, (3, 4, -2))
    assert ref.sample(ref.end_time + 5).yaw == pytest.approx(-3.0)  # the last waypoint keeps the heading
    assert np.allclose(ref.sample(0.5).position, (0, 0, -2))  # holds the first point
    one = Waypoints([(1, 2, -3)])
    assert np.allclose(one.sample(10.0).position, (1, 2, -3))


def test_figure_eight_shape() -> None:
    ref = FigureEight((0, 0, -2), 2.0, 12.0)
    xs = np.array([ref.sample(t).position for t in np.linspace(0, 12, 241)])
    assert xs[:, 0].max() == pytest.approx(2.0, abs=1e-3) and xs[:, 1].max() == pytest.approx(1.0, abs=1e-2)
    assert np.allclose(xs[0], xs[-1]) and np.allclose(xs[:, 2], -2.0)
    assert ref.sample(0.0).yaw == pytest.approx(math.pi / 4)


def test_make_reference_every_kind_and_bad_values() -> None:
    for name in ("paper-helix", "hover", "step", "figure-eight", "spin"):
        sc = load_scenario(name)
        s = make_reference(sc.reference).sample(0.5)
        assert isinstance(s, ReferenceSample) and s.position.shape == (3,)
    sc = load_scenario("hover", ['reference.kind="waypoints"', "reference.waypoints=[[0,0,-2],[1,0,-2,1.0]]"])
    assert isinstance(make_reference(sc.reference), Waypoints)
    with pytest.raises(ValueError, match="radius"):
        Helix(radius=0.0)
    with pytest.raises(ValueError, match="heading"):
        FigureEight(heading="north")
    with pytest.raises(ValueError, match="at least one"):
        Waypoints([])
    with pytest.raises(ValueError, match=r"Waypoints\[1\]"):
        Waypoints([(0, 0, 0), (1, 2)])
