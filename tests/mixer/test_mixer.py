"""Mixer: effectiveness, allocation with PX4 sequential desaturation, thrust curve.

Wrench rows are body FRD ``[tau_x, tau_y, tau_z, F_x, F_y, F_z]``; the
allocator takes collective thrust ``f`` along body -z, so ``F_z = -f``.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mixer import (
    Airframe,
    AirframeError,
    AllocationResult,
    Allocator,
    Rotor,
    command_to_thrust,
    default_airframe,
    effectiveness_matrix,
    thrust_to_command,
)
from mixer.thrust_curve import thrust_to_command_scalar

settings.register_profile("mixer", max_examples=120, deadline=None)
settings.load_profile("mixer")

QUAD = default_airframe("quad_x")
HEXA = default_airframe("hexa_x")
FRAMES = {"quad_x": QUAD, "hexa_x": HEXA}
MODES = ("off", "rp", "rpy")
ALLOCATORS = {(f, m): Allocator(FRAMES[f], m) for f in FRAMES for m in MODES}
KEYS = sorted(ALLOCATORS)

ROWS = [0, 1, 2, 5]  # tau_x, tau_y, tau_z, F_z


def delivered(frame: Airframe, t: np.ndarray) -> np.ndarray:
    """``[tau_x, tau_y, tau_z, f]`` of normalized thrusts, recomputed independently of the allocator."""
    w = effectiveness_matrix(frame) @ t
    return np.r_[w[:3], -w[5]]


def px4_test_quad() -> Airframe:
    """The quad-X of PX4's ControlAllocationSequentialDesaturationTest: arms (+-1, +-1) m, ct 1, km +-0.05."""
    up = (0.0, 0.0, -1.0)
    rotors = (
        Rotor((1.0, 1.0, 0.0), up, 1.0, 0.05),
        Rotor((-1.0, -1.0, 0.0), up, 1.0, 0.05),
        Rotor((1.0, -1.0, 0.0), up, 1.0, -0.05),
        Rotor((-1.0, 1.0, 0.0), up, 1.0, -0.05),
    )
    return Airframe(name="px4-test-quad", mass=0.1, inertia=np.eye(3), rotors=rotors, thr_mdl_fac=0.0)


# --------------------------------------------------------------------------
# Effectiveness
# --------------------------------------------------------------------------


def test_quad_x_effectiveness_signs_follow_px4() -> None:
    b = effectiveness_matrix(QUAD)
    assert b.shape == (6, 4)
    # Rotor 0 front-right CCW: thrust up on the right rolls left (-), at the
    # front pitches nose up (+); a CCW prop's reaction yaws the body CW (+ about down).
    assert b[0, 0] < 0 and b[1, 0] > 0 and b[2, 0] > 0
    # Rotor 2 front-left CW: roll right (+), pitch up (+), yaw (-).
    assert b[0, 2] > 0 and b[1, 2] > 0 and b[2, 2] < 0
    np.testing.assert_allclose(b[3:5], 0.0)
    np.testing.assert_allclose(b[5], -QUAD.ct)
    # Yaw moment magnitude: ct km.
    np.testing.assert_allclose(np.abs(b[2]), QUAD.ct * np.abs(QUAD.km))


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_uniform_thrusts_give_pure_thrust(name: str) -> None:
    frame = FRAMES[name]
    w = effectiveness_matrix(frame) @ np.full(frame.n_rotors, 0.5)
    np.testing.assert_allclose(w[:5], 0.0, atol=1e-12)
    assert -w[5] == pytest.approx(0.5 * frame.max_total_thrust)


# --------------------------------------------------------------------------
# Feasible demands are reproduced exactly
# --------------------------------------------------------------------------


@st.composite
def feasible(draw: st.DrawFn, n: int) -> np.ndarray:
    """Rotor thrusts inside [0.05, 0.95]^n, with the corners (the hard cases) likely."""
    corner = st.sampled_from([0.05, 0.95])
    inner = st.floats(0.05, 0.95)
    return np.array(draw(st.lists(st.one_of(corner, inner), min_size=n, max_size=n)))


@pytest.mark.parametrize("key", KEYS, ids=["-".join(k) for k in KEYS])
@given(data=st.data())
def test_feasible_wrench_is_reproduced(key: tuple[str, str], data: st.DataObject) -> None:
    alloc = ALLOCATORS[key]
    frame = FRAMES[key[0]]
    t = data.draw(feasible(frame.n_rotors))
    demand = delivered(frame, t)
    res = alloc.allocate(demand[:3], float(demand[3]))
    np.testing.assert_allclose(delivered(frame, res.normalized_thrust), demand, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.torque, demand[:3], rtol=0, atol=1e-9)
    assert res.thrust == pytest.approx(demand[3], abs=1e-9)
    assert not res.saturated
    assert np.max(np.abs(res.unallocated_torque)) < 1e-9 and abs(res.unallocated_thrust) < 1e-9
    assert np.all(res.normalized_thrust >= 0.0) and np.all(res.normalized_thrust <= 1.0)


def test_hexa_feasible_demand_needs_the_null_space() -> None:
    # A demand the pseudo-inverse alone puts outside [0, 1] (row sums of
    # |pinv(B4) B4| are 5/3 for hexa-X) but that the rotors can meet.
    t = np.array([0.05, 0.05, 0.05, 0.05, 0.05, 0.95])  # pinv gives rotor 4 at -0.25
    demand = delivered(HEXA, t)
    mix = ALLOCATORS[("hexa_x", "off")].mix
    pinv_t = mix @ np.r_[demand[:3], -demand[3]]
    assert pinv_t.min() < 0.0 or pinv_t.max() > 1.0
    for mode in MODES:
        res = ALLOCATORS[("hexa_x", mode)].allocate(demand[:3], float(demand[3]))
        assert not res.saturated
        np.testing.assert_allclose(delivered(HEXA, res.normalized_thrust), demand, atol=1e-9)


# --------------------------------------------------------------------------
# Any finite demand gives commands in [0, 1] and consistent bookkeeping
# --------------------------------------------------------------------------

any_float = st.floats(allow_nan=False, allow_infinity=False)
moderate = st.floats(-30.0, 30.0)


@pytest.mark.parametrize("key", KEYS, ids=["-".join(k) for k in KEYS])
@given(tx=any_float, ty=any_float, tz=any_float, f=any_float)
def test_commands_in_unit_interval_for_any_finite_demand(
    key: tuple[str, str], tx: float, ty: float, tz: float, f: float
) -> None:
    res = ALLOCATORS[key].allocate(np.array([tx, ty, tz]), f)
    for arr in (res.commands, res.normalized_thrust):
        assert np.all(np.isfinite(arr))
        assert np.all(arr >= 0.0) and np.all(arr <= 1.0)
    assert np.all(np.isfinite(res.torque)) and math.isfinite(res.thrust)


@pytest.mark.parametrize("key", KEYS, ids=["-".join(k) for k in KEYS])
@given(tx=moderate, ty=moderate, tz=st.floats(-5.0, 5.0), f=st.floats(-20.0, 150.0))
def test_unallocated_is_demand_minus_delivered(key: tuple[str, str], tx: float, ty: float, tz: float, f: float) -> None:
    alloc = ALLOCATORS[key]
    frame = FRAMES[key[0]]
    res = alloc.allocate([tx, ty, tz], f)
    got = delivered(frame, res.normalized_thrust)
    np.testing.assert_allclose(res.torque, got[:3], atol=1e-12)
    assert res.thrust == pytest.approx(got[3], abs=1e-12)
    np.testing.assert_allclose(res.unallocated_torque, np.array([tx, ty, tz]) - got[:3], atol=1e-12)
    assert res.unallocated_thrust == pytest.approx(f - got[3], abs=1e-12)
    missed = max(np.max(np.abs(res.unallocated_torque)), abs(res.unallocated_thrust))
    if not res.saturated:
        assert missed < 1e-9
    if missed > 1e-9:
        assert res.saturated
    # The commands are the thrust curve's inverse of the thrusts.
    np.testing.assert_allclose(res.commands, thrust_to_command(res.normalized_thrust, frame.thr_mdl_fac), atol=1e-15)
    np.testing.assert_allclose(command_to_thrust(res.commands, frame.thr_mdl_fac), res.normalized_thrust, atol=1e-12)


def test_result_is_frozen() -> None:
    res = ALLOCATORS[("quad_x", "off")].allocate(np.zeros(3), 40.0)
    assert isinstance(res, AllocationResult)
    with pytest.raises(AttributeError):
        res.saturated = True  # type: ignore[misc]


@pytest.mark.parametrize("key", KEYS, ids=["-".join(k) for k in KEYS])
def test_saturated_flag(key: tuple[str, str]) -> None:
    alloc = ALLOCATORS[key]
    w = FRAMES[key[0]].weight
    assert not alloc.allocate(np.zeros(3), w).saturated
    assert not alloc.allocate(np.array([0.5, -0.5, 0.1]), w).saturated
    assert alloc.allocate(np.array([50.0, 0.0, 0.0]), w).saturated
    assert alloc.allocate(np.zeros(3), 10.0 * w).saturated  # more than full thrust
    assert alloc.allocate(np.zeros(3), -1.0).saturated  # thrust cannot pull down


# --------------------------------------------------------------------------
# Priorities and airmodes (PX4 MC_AIRMODE behaviour)
# --------------------------------------------------------------------------


@pytest.mark.parametrize("key", KEYS, ids=["-".join(k) for k in KEYS])
def test_roll_pitch_kept_yaw_given_up_first(key: tuple[str, str]) -> None:
    alloc = ALLOCATORS[key]
    w = FRAMES[key[0]].weight
    rp = np.array([2.0, 1.0, 0.0])
    assert not alloc.allocate(rp, w).saturated  # roll/pitch alone fit
    res = alloc.allocate(rp + [0.0, 0.0, 3.0], w)  # the yaw does not
    assert res.saturated
    np.testing.assert_allclose(res.torque[:2], rp[:2], atol=1e-9)
    assert 0.0 < res.torque[2] < 3.0
    assert res.unallocated_torque[2] > 0.0


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_off_mode_never_raises_thrust_rp_modes_do(frame: str) -> None:
    # Off: thrust may drop, never rise, and roll is cut to fit. rp/rpy: thrust
    # rises to keep the roll. Demand 1.8x the roll authority at 20 % thrust.
    af = FRAMES[frame]
    f = 0.2 * af.max_total_thrust
    roll = 1.8 * ALLOCATORS[(frame, "off")].max_torque(f)[0]
    off = ALLOCATORS[(frame, "off")].allocate(np.array([roll, 0.0, 0.0]), f)
    assert off.thrust <= f + 1e-9
    assert off.torque[0] < roll - 1e-6
    for mode in ("rp", "rpy"):
        res = ALLOCATORS[(frame, mode)].allocate(np.array([roll, 0.0, 0.0]), f)
        assert res.thrust > f
        assert res.torque[0] == pytest.approx(roll, abs=1e-9)


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_airmode_roll_at_zero_thrust(frame: str) -> None:
    # MC_AIRMODE=0 gives no attitude authority at zero throttle; 1 and 2 raise
    # thrust just enough (the lowest rotor sits at 0) to deliver the roll.
    off = ALLOCATORS[(frame, "off")].allocate(np.array([2.0, 0.0, 0.0]), 0.0)
    np.testing.assert_allclose(off.torque, 0.0, atol=1e-12)
    assert off.thrust == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(off.commands, 0.0)
    for mode in ("rp", "rpy"):
        res = ALLOCATORS[(frame, mode)].allocate(np.array([2.0, 0.0, 0.0]), 0.0)
        np.testing.assert_allclose(res.torque, [2.0, 0.0, 0.0], atol=1e-9)
        assert res.thrust > 0.0
        assert res.normalized_thrust.min() == pytest.approx(0.0, abs=1e-12)
        assert res.saturated  # the thrust demand was not met


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_airmode_yaw_at_zero_thrust_only_rpy(frame: str) -> None:
    for mode in ("off", "rp"):
        res = ALLOCATORS[(frame, mode)].allocate(np.array([0.0, 0.0, 1.0]), 0.0)
        np.testing.assert_allclose(res.torque, 0.0, atol=1e-12)
        assert res.thrust == pytest.approx(0.0, abs=1e-12)
    res = ALLOCATORS[(frame, "rpy")].allocate(np.array([0.0, 0.0, 1.0]), 0.0)
    np.testing.assert_allclose(res.torque, [0.0, 0.0, 1.0], atol=1e-9)
    assert res.thrust > 0.0


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_yaw_at_full_thrust_takes_thrust_headroom(frame: str) -> None:
    # PX4 mixYaw: yaw may push rotors to 1.15, then thrust is reduced to fit,
    # so some yaw authority remains at full throttle in every airmode.
    af = FRAMES[frame]
    f = 0.98 * af.max_total_thrust
    for mode in MODES:
        res = ALLOCATORS[(frame, mode)].allocate(np.array([0.0, 0.0, 1.0]), f)
        assert res.torque[2] > 0.5
        assert res.thrust < f
        np.testing.assert_allclose(res.torque[:2], 0.0, atol=1e-9)


# PX4's own unit tests (ControlAllocationSequentialDesaturationTest.cpp, MC_AIRMODE=0)
# on their test quad; the expected rotor thrusts are the ones PX4 asserts. The
# last two are ours, derived by hand from PX4's algorithm (comments).
PX4_CASES = [
    # mode, (roll, pitch, yaw, thrust_z), expected t
    ("off", (0.0, 0.0, 1.0, 0.0), [0.0, 0.0, 0.0, 0.0]),  # AirmodeDisabledOnlyYaw
    ("off", (0.0, 0.0, 0.0, -0.75), [0.1875] * 4),  # AirmodeDisabledThrustZ
    ("off", (0.0, 0.0, 0.02, -0.75), [0.2875, 0.2875, 0.0875, 0.0875]),  # ThrustAndYaw
    ("off", (0.0, 0.0, 0.25, -0.75), [0.375, 0.375, 0.0, 0.0]),  # ThrustAndSaturatedYaw
    ("off", (0.0, 0.1, 0.0, -0.75), [0.2125, 0.1625, 0.2125, 0.1625]),  # ThrustAndPitch
    ("off", (0.0, 0.0, 1.0, -3.2), [1.0, 1.0, 0.3, 0.3]),  # ReducedThrustAndYaw (15 % yaw margin)
    ("off", (0.0, 2.0, 0.0, -3.0), [1.0, 0.0, 1.0, 0.0]),  # ReducedThrustAndPitch
    # rpy: mix [0.5, 0.75, -0.25, -0.5]; thrust: +0.5 then half of -0.25 ->
    # [0.875, 1.125, 0.125, -0.125]; yaw: k_min = -0.125 from both ends -> below.
    ("rpy", (0.5, 0.0, 0.1, -0.5), [0.75, 1.0, 0.25, 0.0]),
    # rp: roll+thrust [0, 0.25, 0.25, 0] fit; + yaw [0.5, 0.75, -0.25, -0.5];
    # yaw desaturation takes all of the yaw back (k = -0.5): yaw is lost.
    ("rp", (0.5, 0.0, 0.1, -0.5), [0.0, 0.25, 0.25, 0.0]),
]


@pytest.mark.parametrize(("mode", "control", "expected"), PX4_CASES)
def test_px4_sequential_desaturation_cases(mode: str, control: tuple[float, ...], expected: list[float]) -> None:
    alloc = Allocator(px4_test_quad(), mode)
    res = alloc.allocate(np.array(control[:3]), -control[3])
    np.testing.assert_allclose(res.normalized_thrust, expected, atol=1e-12)


EXTREMES = [
    (1.7e308, -1.7e308, 1.7e308, 1.7e308),
    (-1.7e308, 1.7e308, -1.7e308, -1.7e308),
    (0.0, 0.0, 1.7e308, 0.0),
    (1e300, 0.0, 0.0, 40.0),
    (5e-324, -5e-324, 5e-324, 5e-324),
]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("demand", EXTREMES)
def test_extreme_demands_stay_finite(mode: str, demand: tuple[float, ...]) -> None:
    # The PX4 test quad has yaw entries of 5 in pinv(B4): 5 x 1.7e308 overflows
    # unless huge demands are scaled first.
    for frame in (px4_test_quad(), QUAD, HEXA):
        res = Allocator(frame, mode).allocate(np.array(demand[:3]), demand[3])
        assert np.all(np.isfinite(res.normalized_thrust))
        assert np.all((res.commands >= 0.0) & (res.commands <= 1.0))
        assert np.all(np.isfinite(res.torque)) and np.all(np.isfinite(res.unallocated_torque))


@pytest.mark.parametrize("mode", MODES)
def test_huge_torque_keeps_its_direction(mode: str) -> None:
    # Beyond 1e6 x authority the torque is scaled as a vector: the result no
    # longer depends on the magnitude, only on the direction.
    alloc = ALLOCATORS[("quad_x", mode)]
    direction = np.array([0.6, -0.8, 0.2])
    a = alloc.allocate(1e12 * direction, 40.0)
    b = alloc.allocate(1e300 * direction, 40.0)
    np.testing.assert_allclose(a.normalized_thrust, b.normalized_thrust, atol=1e-12)
    assert a.saturated and b.saturated


# --------------------------------------------------------------------------
# Helpers, validation, speed
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_hover_helpers(name: str) -> None:
    frame = FRAMES[name]
    alloc = Allocator(frame)
    t = alloc.hover_normalized_thrust()
    np.testing.assert_allclose(t, frame.weight / frame.max_total_thrust, rtol=1e-12)
    np.testing.assert_allclose(delivered(frame, t), [0.0, 0.0, 0.0, frame.weight], atol=1e-9)
    u = alloc.hover_commands()
    np.testing.assert_allclose(command_to_thrust(u, frame.thr_mdl_fac), t, atol=1e-12)
    assert np.all(u > t)  # fac > 0: the quadratic part needs a larger command


@pytest.mark.parametrize("key", KEYS, ids=["-".join(k) for k in KEYS])
def test_max_torque_is_the_saturation_edge(key: tuple[str, str]) -> None:
    alloc = ALLOCATORS[key]
    w = FRAMES[key[0]].weight
    lim = alloc.max_torque()
    assert np.all(lim > 0.0)
    for j in range(3):
        for sign in (1.0, -1.0):
            tau = np.zeros(3)
            tau[j] = sign * 0.999 * lim[j]
            assert not alloc.allocate(tau, w).saturated
            tau[j] = sign * 1.001 * lim[j]
            # Hexa-X can go past the pseudo-inverse edge with its null space.
            if FRAMES[key[0]].n_rotors == 4:
                assert alloc.allocate(tau, w).saturated
    np.testing.assert_array_equal(alloc.max_torque(-1.0), 0.0)
    np.testing.assert_array_equal(alloc.max_torque(2.0 * FRAMES[key[0]].max_total_thrust), 0.0)


@pytest.mark.parametrize(
    ("torque", "thrust", "field"),
    [
        ([math.nan, 0.0, 0.0], 40.0, "torque"),
        ([0.0, math.inf, 0.0], 40.0, "torque"),
        ([0.0, 0.0, -math.inf], 40.0, "torque"),
        ([0.0, 0.0, 0.0], math.nan, "thrust"),
        ([0.0, 0.0, 0.0], math.inf, "thrust"),
        ([0.0, 0.0], 40.0, "torque"),
        ([[0.0], [0.0], [0.0]], 40.0, "torque"),
        (["a", "b", "c"], 40.0, "torque"),
        ([0.0, 0.0, 0.0], "forty", "thrust"),
        ([0.0, 0.0, 0.0], None, "thrust"),
    ],
)
def test_bad_demand_raises_naming_the_field(torque: object, thrust: object, field: str) -> None:
    alloc = ALLOCATORS[("quad_x", "off")]
    with pytest.raises(ValueError, match=field):
        alloc.allocate(torque, thrust)  # type: ignore[arg-type]


def test_nan_in_a_numpy_torque_raises() -> None:
    with pytest.raises(ValueError, match=r"torque \(N m\): expected 3 finite numbers"):
        ALLOCATORS[("hexa_x", "rpy")].allocate(np.array([0.0, math.nan, 0.0]), 40.0)


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="airmode"):
        Allocator(QUAD, "full")
    with pytest.raises(TypeError, match="airframe"):
        Allocator("quad_x")  # type: ignore[arg-type]
    up = (0.0, 0.0, -1.0)
    centred = Airframe(
        name="all-at-centre",
        mass=1.0,
        inertia=np.eye(3),
        rotors=tuple(Rotor((0.0, 0.0, 0.0), up, 10.0, km) for km in (0.05, -0.05, 0.05, -0.05)),
    )
    with pytest.raises(AirframeError, match="rank"):
        Allocator(centred)


def test_allocation_is_fast() -> None:
    # ARCHITECTURE.md section 7: a 250 Hz loop benchmarked against rotorpy. Budget ~20 us on
    # an idle machine; the bound here leaves room for a loaded CI box.
    alloc = ALLOCATORS[("quad_x", "off")]
    tau = np.array([0.3, -0.2, 0.05])
    sat = np.array([8.0, -3.0, 2.0])
    for demand in (tau, sat):
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(2000):
                alloc.allocate(demand, 40.0)
            runs.append((time.perf_counter() - t0) / 2000)
        assert statistics.median(runs) < 60e-6


# --------------------------------------------------------------------------
# Thrust curve (PX4 THR_MDL_FAC)
# --------------------------------------------------------------------------

unit = st.floats(0.0, 1.0)


@given(unit, unit)
def test_thrust_curve_round_trips(u: float, fac: float) -> None:
    t = command_to_thrust(u, fac)
    assert isinstance(t, float)
    assert 0.0 <= t <= 1.0
    assert thrust_to_command(t, fac) == pytest.approx(u, abs=1e-12)
    assert command_to_thrust(thrust_to_command(u, fac), fac) == pytest.approx(u, abs=1e-12)
    assert thrust_to_command_scalar(t, fac) == pytest.approx(thrust_to_command(t, fac), abs=1e-15)


@given(st.lists(unit, min_size=2, max_size=20), unit)
def test_thrust_curve_is_monotonic(us: list[float], fac: float) -> None:
    u = np.sort(np.array(us))
    t = command_to_thrust(u, fac)
    assert isinstance(t, np.ndarray) and t.shape == u.shape
    assert np.all(np.diff(t) >= 0.0)
    assert np.all(np.diff(thrust_to_command(t, fac)) >= -1e-15)


@given(st.floats(0.0, 1.0), st.floats(0.05, 1.0))
def test_inverse_matches_px4_formula(t: float, fac: float) -> None:
    # FunctionMotors::updateValues: u = -b/(2a) + sqrt(b^2/(4a^2) + t/a), a = fac, b = 1 - fac.
    a, b = fac, 1.0 - fac
    px4 = -b / (2 * a) + math.sqrt(b * b / (4 * a * a) + t / a)
    assert thrust_to_command(t, fac) == pytest.approx(px4, abs=1e-12)


def test_thrust_curve_special_cases() -> None:
    u = np.linspace(0.0, 1.0, 11)
    np.testing.assert_array_equal(command_to_thrust(u, 0.0), u)
    np.testing.assert_array_equal(thrust_to_command(u, 0.0), u)
    np.testing.assert_allclose(command_to_thrust(u, 1.0), u**2)
    np.testing.assert_allclose(thrust_to_command(u, 1.0), np.sqrt(u), atol=1e-15)
    assert thrust_to_command(0.0, 1.0) == 0.0  # the 0/0 corner
    assert thrust_to_command(1.0, 0.3) == 1.0 and command_to_thrust(1.0, 0.3) == 1.0
    # Tiny fac: the rationalised root stays exact where PX4's form cancels.
    assert thrust_to_command(0.5, 1e-12) == pytest.approx(0.5, abs=1e-12)
    # Clipping and shapes.
    np.testing.assert_array_equal(command_to_thrust([-0.5, 1.5], 0.3), [0.0, 1.0])
    np.testing.assert_array_equal(thrust_to_command([[-1.0], [2.0]], 0.3), [[0.0], [1.0]])


@pytest.mark.parametrize("fac", [-0.1, 1.1, math.nan, "x"])
def test_thrust_curve_rejects_bad_fac(fac: object) -> None:
    with pytest.raises(ValueError, match="fac"):
        command_to_thrust(0.5, fac)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fac"):
        thrust_to_command(0.5, fac)  # type: ignore[arg-type]


def test_thrust_curve_rejects_nan_input() -> None:
    with pytest.raises(ValueError, match="u"):
        command_to_thrust([0.5, math.nan], 0.3)
    with pytest.raises(ValueError, match="t"):
        thrust_to_command(math.inf, 0.3)
