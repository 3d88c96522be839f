"""The in-process closed loop: the team's must-show on paper-helix, ZOH, determinism, divergence, CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from geopid.lab import fly_offline
from geopid.lab.offline import FlightResult, compute_metrics, run_flight
from geopid.scenario import load_scenario
from geopid.so3 import angle

ROOT = Path(__file__).resolve().parents[3]

_CACHE: dict[tuple[str, str, str], tuple[FlightResult, dict[str, Any]]] = {}


def flight(
    controller: str, actuation: str = "wrench", variant: str = "corrected"
) -> tuple[FlightResult, dict[str, Any]]:
    """paper-helix with one attitude law (cached: each flight is flown once per session)."""
    key = (controller, actuation, variant)
    if key not in _CACHE:
        sc = load_scenario(
            "paper-helix",
            [f"control.attitude={controller}", f"plant.actuation={actuation}", f"control.variant={variant}"],
        )
        res = run_flight(sc)
        _CACHE[key] = (res, compute_metrics(res, sc.metrics_window))
    return _CACHE[key]


# ------------------------------------------------------------------ the must-show (team issue)


@pytest.mark.parametrize("actuation", ["wrench", "motors"])
@pytest.mark.parametrize("variant", ["paper", "corrected"])
def test_geometric_pid_tracks_paper_helix(variant: str, actuation: str) -> None:
    res, m = flight("geometric_pid", actuation, variant)
    assert not m["diverged"] and res.n == 3000
    # measured (wrench and motors alike): att RMS 0.082 deg, pos RMS 2.2 mm, |tau| mean 0.129 N m
    assert m["att_rms_deg"] < 0.2 and m["att_max_deg"] < 0.3
    assert m["pos_rms_m"] < 0.01 and m["omega_rms"] < 0.02
    # the transient from 1 m off decays: the last 10 s are far better than the first second
    assert res.pos_err[0] == pytest.approx(1.0) and res.pos_err[-1] < 0.01


@pytest.mark.parametrize("actuation", ["wrench", "motors"])
@pytest.mark.parametrize("variant", ["paper", "corrected"])
def test_pid_beats_pd_by_four(variant: str, actuation: str) -> None:
    """Steady attitude RMS and position RMS of the PID at most a quarter of the geometric PD's."""
    _, pid = flight("geometric_pid", actuation, variant)
    _, pd = flight("geometric_pd", actuation, variant)
    assert not pd["diverged"]
    # measured: att 0.082 vs 0.463 deg (ratio 0.18), pos 2.2 vs 18.6 mm (ratio 0.12)
    assert pid["att_rms_deg"] <= 0.25 * pd["att_rms_deg"]
    assert pid["pos_rms_m"] <= 0.25 * pd["pos_rms_m"]


@pytest.mark.parametrize("actuation", ["wrench", "motors"])
def test_euler_pid_wrapped_flies_and_unwrapped_is_hit_at_the_yaw_seam(actuation: str) -> None:
    """The wrapped Euler PID tracks; the unwrapped one takes a 2 pi yaw-error jump each time psi_d crosses +-pi.

    Finding (reported to the lead): with the paper-helix gains the unwrapped
    Euler PID does NOT diverge by ARCHITECTURE.md section 8's criterion (NaN or > 90 deg at the
    end): each crossing (t = 12.5, 22.5 s, ...) gives a one-tick ~150 N m torque
    spike and a ~27 deg (wrench; ~8 deg through the mixer, which clips the
    spike) attitude transient, and it recovers within a second.
    """
    res_w, wrapped = flight("euler_pid", actuation)
    res_u, unwrapped = flight("euler_pid_unwrapped", actuation)
    assert not wrapped["diverged"] and wrapped["att_max_deg"] < 1.0
    assert unwrapped["att_max_deg"] > 5.0 and unwrapped["att_max_deg"] > 20 * wrapped["att_max_deg"]
    assert unwrapped["tau_max"] > 100.0 and unwrapped["att_rms_deg"] > 10 * wrapped["att_rms_deg"]
    # the transient sits at the yaw seam: psi_d jumps by 2 pi within the 0.5 s before the worst error
    worst = int(np.argmax(res_u.att_err_deg * (res_u.t > 5.0)))
    jumps = np.flatnonzero(np.abs(np.diff(res_u.yaw_d)) > math.pi) + 1
    assert np.any((jumps <= worst) & (res_u.t[worst] - res_u.t[jumps] < 0.5))


def test_motors_give_the_same_ordering_as_the_wrench() -> None:
    for act in ("wrench", "motors"):
        _, pid = flight("geometric_pid", act)
        _, pd = flight("geometric_pd", act)
        _, eu = flight("euler_pid", act)
        _, un = flight("euler_pid_unwrapped", act)
        assert pid["att_rms_deg"] < pd["att_rms_deg"] < un["att_rms_deg"]
        assert pid["pos_rms_m"] < pd["pos_rms_m"]
        assert eu["att_max_deg"] < un["att_max_deg"]
    # the motor path is really taken: commands recorded, thrust through the allocator
    res, _ = flight("geometric_pid", "motors")
    assert np.all(np.isfinite(res.motor_commands)) and np.all((res.motor_commands >= 0) & (res.motor_commands <= 1))
    assert np.allclose(res.thrust_delivered[100:], res.thrust[100:], rtol=1e-6)
    wres, _ = flight("geometric_pid", "wrench")
    assert np.all(np.isnan(wres.motor_commands))


# ------------------------------------------------------------------ the loop itself


def test_initial_state_is_design_8() -> None:
    res, _ = flight("geometric_pid")
    sc = load_scenario("paper-helix")
    assert np.allclose(res.position[0], res.position_d[0] + np.array(sc.initial.offset))
    assert np.linalg.norm(res.position[0] - res.position_d[0]) == pytest.approx(1.0)
    assert np.allclose(res.velocity[0], 0) and np.allclose(res.omega[0], 0)
    psi0 = math.pi / 2  # psi_d(0) = w 0 + pi/2
    assert np.allclose(res.R[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)  # level, heading psi_d(0)
    assert res.yaw_d[0] == pytest.approx(psi0)


def test_recorded_errors_are_paper_3_and_4() -> None:
    res, _ = flight("geometric_pid")
    for k in (0, 7, 1234, 2999):
        Q = res.R_d[k].T @ res.R[k]
        assert res.att_err_deg[k] == pytest.approx(math.degrees(angle(Q)), abs=1e-9)
        w = res.omega[k] - Q.T @ res.Omega_d[k]
        assert np.allclose(res.omega_err_vec[k], w) and res.omega_err[k] == pytest.approx(np.linalg.norm(w))
    # the geometric PID's integrator is recorded and non-zero under the constant disturbance
    assert np.all(np.isfinite(res.F_I)) and np.linalg.norm(res.F_I[-1]) > 1e-3


def test_zero_order_hold_at_a_slower_control_rate() -> None:
    res = run_flight(load_scenario("paper-helix", ["control.rate=25", "duration=2"]))
    assert res.control_dt == pytest.approx(0.04) and res.n == 200
    tau = res.torque.reshape(50, 4, 3)
    assert np.all(tau == tau[:, :1, :])  # held over the 4 physics steps of a tick
    assert not np.all(tau[1:, 0] == tau[:-1, 0])
    # the finite difference runs at the control period: Omega_d ~ the helix yaw rate w
    assert res.Omega_d[-1] @ np.array([0, 0, 1.0]) == pytest.approx(2 * math.pi / 10, rel=0.05)


def test_deterministic_for_a_seed() -> None:
    ov = [
        "duration=3",
        "noise.position_std=0.01",
        "noise.omega_std=0.01",
        "initial.position_std=0.2",
        "initial.attitude_std_deg=5",
    ]
    a = run_flight(load_scenario("paper-helix", ov), seed=3)
    b = run_flight(load_scenario("paper-helix", ov), seed=3)
    c = run_flight(load_scenario("paper-helix", ov), seed=4)
    assert np.array_equal(a.position, b.position) and np.array_equal(a.torque, b.torque)
    assert not np.array_equal(a.position, c.position)
    # without noise the seed does not matter
    d = run_flight(load_scenario("paper-helix", ["duration=1"]), seed=1)
    e = run_flight(load_scenario("paper-helix", ["duration=1"]), seed=2)
    assert np.array_equal(d.R, e.R)


def test_analytic_omega_d_agrees_with_the_finite_difference_in_flight() -> None:
    res_fd, m_fd = flight("geometric_pid")
    res_an = run_flight(load_scenario("paper-helix", ["reference.omega_d=analytic"]))
    m_an = compute_metrics(res_an)
    sel = res_fd.t > 2.0
    # FD = mid-point rate (half a step late): O(h) apart, h = 0.01 s; |Omega_d| ~ 0.63 rad/s
    assert np.max(np.abs(res_an.Omega_d[sel] - res_fd.Omega_d[sel])) < 0.01
    assert np.max(np.abs(res_an.dOmega_d[sel] - res_fd.dOmega_d[sel])) < 0.02
    assert m_an["att_rms_deg"] == pytest.approx(m_fd["att_rms_deg"], rel=0.1) and not m_an["diverged"]


def test_paper_finite_difference_amplifies_position_noise() -> None:
    """Design note "Omega_d from noisy R_d": 1 cm of position noise tilts R_d by ~P sigma/(m g) per tick,
    and the paper's FD turns that into dOmega_d noise ~ 1/h^2; the analytic reference does not difference.

    Measured (paper-helix, 30 s): |tau| mean 13.6 N m (FD) vs 0.15 N m (analytic), 0.13 without noise.
    """
    ov = ["noise.position_std=0.01", "duration=10", "metrics_window=5"]
    fd = compute_metrics(run_flight(load_scenario("paper-helix", ov)), 5.0)
    an = compute_metrics(run_flight(load_scenario("paper-helix", ov + ["reference.omega_d=analytic"])), 5.0)
    assert fd["tau_mean"] > 20 * an["tau_mean"] and an["tau_mean"] < 0.3
    assert fd["omega_rms"] > 20 * an["omega_rms"]


class _Constant:
    """An attitude 'law' following the interface that returns a fixed torque."""

    name = "constant"

    def __init__(self, tau: tuple[float, float, float]) -> None:
        self.tau = np.array(tau, dtype=float)
        self.calls = 0
        self.saturated_seen: list[bool] = []

    def update(self, R: Any, Omega: Any, ref: Any, dt: float, saturated: bool = False) -> np.ndarray:
        self.calls += 1
        self.saturated_seen.append(saturated)
        return self.tau


def test_any_controller_object_and_blow_up_stops_instead_of_raising() -> None:
    c = _Constant((0.0, 0.0, 0.0))
    res = run_flight(load_scenario("hover", ["duration=1", "disturbance.kind=none", "initial.offset=[0,0,0]"]), c)
    assert c.calls == 100 and not res.diverged and res.controller == "constant"
    assert np.all(np.isnan(res.F_I))  # no integrator state on this object
    spin = _Constant((5.0, 0.0, 0.0))  # full roll torque forever: tumbles, falls
    res = run_flight(load_scenario("hover", ["plant.ground=false"]), spin)
    m = compute_metrics(res)
    assert res.diverged and res.n < 3000 and m["diverged"] and "body rate" in res.reason
    nan = _Constant((math.nan, 0.0, 0.0))
    res = run_flight(load_scenario("hover"), nan)
    assert res.diverged and "numerical" in res.reason and res.n == 0
    assert compute_metrics(res)["diverged"] and math.isnan(compute_metrics(res)["att_rms_deg"])
    fall = _Constant((2.0, 0.0, 0.0))
    res = run_flight(load_scenario("hover"), fall)  # with the ground on: a crash ends the flight
    assert res.diverged and "ground" in res.reason


def test_saturation_is_fed_back_to_the_controller() -> None:
    c = _Constant((30.0, 0.0, 0.0))  # far beyond the rotors' roll authority
    res = run_flight(load_scenario("hover", ["plant.actuation=motors", "duration=0.05", "plant.ground=false"]), c)
    assert res.saturated.all() and c.saturated_seen[0] is False and all(c.saturated_seen[1:])
    assert np.all(np.abs(res.torque_delivered[:, 0]) < 30.0)


def test_metrics_window_and_end_attitude_rule() -> None:
    res = run_flight(load_scenario("hover", ["duration=3", "metrics_window=1"]))
    res.att_err_deg = res.t.copy()  # a known series: att error = t deg
    m = compute_metrics(res, window=1.0)
    tail = res.t[res.t >= 2.0 - 1e-9]
    assert m["att_rms_deg"] == pytest.approx(math.sqrt(np.mean(tail**2)))
    assert m["att_max_deg"] == pytest.approx(2.99) and not m["diverged"]
    res.att_err_deg[-1] = 91.0  # above 90 deg at the end: diverged (ARCHITECTURE.md section 8)
    assert compute_metrics(res, window=1.0)["diverged"]
    with pytest.raises(ValueError):
        compute_metrics(res, window=0.0)
    assert set(m) == {"att_rms_deg", "att_max_deg", "omega_rms", "pos_rms_m", "tau_mean", "tau_max", "diverged"}


def test_a_30_s_flight_is_fast() -> None:
    res, _ = flight("geometric_pid")
    # measured about 0.2-0.3 s on this machine; the bound leaves room for a loaded CI box
    assert res.wall_time < 1.5


def test_bundled_scenarios_fly() -> None:
    for name in ("hover", "step", "figure-eight", "spin"):
        res = run_flight(load_scenario(name, ["duration=12", "metrics_window=4"]))
        m = compute_metrics(res, 4.0)
        assert not m["diverged"] and m["att_rms_deg"] < 0.5 and m["pos_rms_m"] < 0.05, (name, m)


# ------------------------------------------------------------------ CLI


def test_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    rc = fly_offline.main(
        ["paper-helix", "--set", "duration=3", "--set", "metrics_window=1", "--json", "--controller", "geometric_pd"]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "geometric_pd" and out["flown_s"] == pytest.approx(3.0)
    assert set(out) >= {"att_rms_deg", "att_max_deg", "omega_rms", "pos_rms_m", "tau_mean", "tau_max", "diverged"}


def test_cli_text_and_save(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    f = tmp_path / "run.npz"
    assert fly_offline.main(["hover", "--set", "duration=1", "--set", "metrics_window=1", "--save", str(f)]) == 0
    text = capsys.readouterr().out
    assert "att_rms_deg" in text and "hover" in text
    data = np.load(f)
    assert data["position"].shape == (100, 3)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--set", "control.attitude_gains.k_i=0"], "did you mean 'k_I'"),
        (["paper_helx"], "did you mean 'paper-helix'"),
        (["--controller", "pid"], "control.attitude"),
        (["--set", "control.attitude_gains.k_D=0.1"], "Theorem 1"),
    ],
)
def test_cli_bad_input_is_one_clear_line(capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    assert fly_offline.main(args) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.startswith("error: ")


def test_cli_subprocess_no_traceback() -> None:
    p = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "fly_offline.py"), "--set", "plant.integrator=rk4"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "plant.integrator" in p.stderr and "'lgvi'" in p.stderr
    assert "Traceback" not in p.stderr


def test_analytic_omega_d_tracks_the_tilt_limited_attitude() -> None:
    """With ``reference.omega_d = "analytic"`` the law tracks the position loop's tilt-limited ``R_d``.

    One composition (``ControlStack``) serves the companion and this loop; before it, this loop
    gave the law the unlimited attitude of the flat-output reference while the companion flew the
    limited one (docs/design_notes.md, "The offline closed loop").
    """
    limit = 8.0
    ov = ["reference.omega_d=analytic", f"control.position_gains.max_tilt_deg={limit}", "duration=6"]
    res = run_flight(load_scenario("step", ov))
    tilt = np.degrees(np.arccos(np.clip(res.R_d[:, 2, 2], -1.0, 1.0)))
    assert res.position_saturated.any(), "the tilt limit must act for this test to mean anything"
    assert tilt.max() <= limit + 1e-6
