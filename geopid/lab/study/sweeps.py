r"""Sweeps beyond the paper: disturbance frequency, spin rate, large initial attitude errors.

* :func:`freq_sweep`: the paper-helix flight (``geopid/lab/offline.py``) of the
  geometric PID and PD with the disturbance's angular frequency swept; the
  PID/PD ratios of the steady-state metrics (ARCHITECTURE.md section 8) against frequency, for
  the full ``D(t)`` and for its sinusoidal part alone.
* :func:`spin_sweep`: the attitude loop alone on the batch plant
  (``sim_bridge.plant.batch.BatchQuadrotor``) tracking a fast tumbling
  ``R_d(t)`` (:class:`BatchTumbling`, the vectorised
  ``companion.control.attitude_reference.TumblingAttitude``), both variants of
  the law, the scenario's and soft gains, at the paper's step and a fine step.
* :func:`large_angle_sweep`: regulation to ``R_d = I`` from rest at initial
  errors up to 180 deg about many axes (almost-global convergence, Theorem 1
  and Lemma 1: the critical points of ``<K, I - Q>`` are ``I`` and the three
  rotations by pi about ``e_i``).

All batch runs use :class:`companion.control.attitude.geometric_pid_batch.BatchGeometricPID`
(the vectorised paper law (7)-(8)), the torque applied directly (``step_wrench``), thrust =
weight (the translation is irrelevant; no ground), control at every physics step.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.control.attitude.geometric_pid_batch import BatchGeometricPID
from companion.control.attitude_reference import TumblingAttitude
from geopid.so3 import angle_batch, exp, exp_batch
from mixer import Airframe
from sim_bridge.plant.batch import BatchQuadrotor, BatchState

Array = NDArray[np.float64]

#: A vehicle whose body rate exceeds this (rad/s) or whose |F_I| exceeds F_LOST is lost:
#: its torque is set to zero from then on (a torque-free body stays finite).
RATE_LOST = 1000.0
F_LOST = 1e4


# --------------------------------------------------------------------------
# Batch tumbling reference
# --------------------------------------------------------------------------


class BatchTumbling:
    """N tumbling references ``R_d(t) = R0 exp(alpha a^) exp(beta b^)`` differing only in the spin rate.

    The formulas are :class:`companion.control.attitude_reference.TumblingAttitude`'s
    (``alpha = w t`` about the world axis ``a``, ``beta = amp sin(nu t)`` about the
    body axis ``b``; ``Omega_d = beta' b + w B^T a``,
    ``dOmega_d = beta'' b - w beta' b^ B^T a``), vectorised over the rates ``w`` (N,) rad/s.
    Built from one ``TumblingAttitude`` (its axes, nod and ``R0``) and the rates.
    """

    def __init__(self, template: TumblingAttitude, rates: ArrayLike) -> None:
        self.a, self.b, self.amp, self.nu, self.R0 = template.a, template.b, template.amp, template.nu, template.R0
        self.rates = np.asarray(rates, dtype=float).reshape(-1)

    @property
    def n(self) -> int:
        return int(self.rates.size)

    def sample(self, t: float) -> tuple[Array, Array, Array]:
        """``(R_d (N, 3, 3), Omega_d (N, 3) rad/s, dOmega_d (N, 3) rad/s^2)`` at ``t`` (s)."""
        w = self.rates
        sn, cs = math.sin(self.nu * t), math.cos(self.nu * t)
        beta, dbeta, ddbeta = self.amp * sn, self.amp * self.nu * cs, -self.amp * self.nu * self.nu * sn
        B = exp(beta * self.b)
        bta = B.T @ self.a
        R = np.einsum("ij,njk->nik", self.R0, exp_batch((w * t)[:, None] * self.a[None, :])) @ B
        om = dbeta * self.b[None, :] + w[:, None] * bta[None, :]
        dom = ddbeta * self.b[None, :] - (w * dbeta)[:, None] * np.cross(self.b, bta)[None, :]
        return R, om, dom


# --------------------------------------------------------------------------
# The attitude loop alone, N vehicles
# --------------------------------------------------------------------------


@dataclass
class BatchRun:
    """Result of :func:`simulate_attitude_batch` (N vehicles).

    Attributes:
        t: (M,) s, recorded times. err_deg: (N, M) angle of ``Q`` (deg).
        lost: (N,) bool, rate above RATE_LOST or |F_I| above F_LOST at some step.
        settle_time: (N,) s after which the error stays below ``settle_deg`` (inf if never).
        max_last: (N,) deg, the largest error over the last ``last_window`` s.
        final_deg: (N,) deg at the end. wall: s.
    """

    t: Array
    err_deg: Array
    lost: NDArray[np.bool_]
    settle_time: Array
    max_last: Array
    final_deg: Array
    wall: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def simulate_attitude_batch(
    airframe: Airframe,
    ctrl: BatchGeometricPID,
    reference: Callable[[float], tuple[Array, Array, Array]],
    R0: Array,
    Omega0: Array,
    h: float,
    T: float,
    *,
    integrator: str = "paper",
    settle_deg: float = 1.0,
    last_window: float = 2.0,
    record_every: int = 1,
) -> BatchRun:
    """Fly N attitude loops on the batch plant for ``T`` s at step ``h`` (control = physics step).

    Args:
        reference: ``t -> (R_d (N,3,3), Omega_d (N,3), dOmega_d (N,3))``.
        R0, Omega0: (N, 3, 3), (N, 3) initial attitude and body rate (rad/s).
        integrator: the plant's rotation scheme (``"paper"`` default, the paper's 5.1).
    """
    import time

    n = ctrl.n
    plant = BatchQuadrotor(airframe, n, integrator=integrator, motor_time_constant=0.0, disturbance=None, ground=False)
    s = BatchState(
        0.0, np.tile([0.0, 0.0, -100.0], (n, 1)), np.zeros((n, 3)), R0, Omega0, np.zeros((n, plant.n_rotors))
    )
    thrust = np.full(n, airframe.weight)
    steps = int(round(T / h))
    alive = np.ones(n, dtype=bool)
    last_above = np.zeros(n)
    ever_below = np.zeros(n, dtype=bool)
    max_last = np.zeros(n)
    t_rec, e_rec = [], []
    err = np.zeros(n)
    ctrl.reset()
    wall0 = time.perf_counter()
    for k in range(steps + 1):
        t = k * h
        Rd, Od, dOd = reference(t)
        Q = np.einsum("nki,nkj->nij", Rd, s.R)
        err = np.where(alive, np.degrees(angle_batch(Q)), 180.0)
        above = err >= settle_deg
        last_above = np.where(above, t, last_above)
        ever_below |= ~above
        if t >= T - last_window - 1e-9:
            max_last = np.maximum(max_last, err)
        if k % record_every == 0:
            t_rec.append(t)
            e_rec.append(err)
        if k == steps:
            break
        tau = ctrl.update(s.R, s.omega, Rd, Od, dOd, h, active=alive)
        alive &= ~((np.einsum("ni,ni->n", s.omega, s.omega) > RATE_LOST**2) | (np.abs(ctrl.F_I).max(axis=1) > F_LOST))
        tau = np.where(alive[:, None], tau, 0.0)
        s = plant.step_wrench(s, thrust, tau, h)
    wall = time.perf_counter() - wall0
    settle = np.where(err < settle_deg, last_above + h, math.inf)
    return BatchRun(np.array(t_rec), np.stack(e_rec, axis=1), ~alive, settle, max_last, err, wall)


def progress(msg: str) -> None:
    """One progress line on stderr."""
    print(msg, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------
# Disturbance frequency sweep (offline flights)
# --------------------------------------------------------------------------


def freq_sweep(
    freqs: Sequence[float],
    duration: float | None = None,
    window: float | None = None,
    report: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """PID (paper variant) and PD on paper-helix with the disturbance's ``omega`` (rad/s) swept.

    Two disturbance families: ``"full"`` (ARCHITECTURE.md section 8's ``D(t)`` with only ``omega``
    changed) and ``"sine_only"`` (its constant part set to zero). Returns, per
    family, lists over ``freqs`` of the PID and PD metrics and the ratios
    ``att_ratio``, ``omega_ratio``, ``pos_ratio``, ``tau_ratio`` (PID / PD).
    """
    from geopid.lab.offline import compute_metrics, run_flight
    from geopid.scenario import load_scenario

    laws = {"pid": ("control.variant=paper",), "pd": ("control.attitude=geometric_pd", "control.variant=paper")}
    fams = {"full": (), "sine_only": ("disturbance.constant=[0.0, 0.0, 0.0]",)}
    extra: tuple[str, ...] = ()
    if duration is not None:
        extra += (f"duration={duration}",)
    if window is not None:
        extra += (f"metrics_window={window}",)
    out: dict[str, Any] = {"freqs": [float(f) for f in freqs], "families": {}}
    for fam, fov in fams.items():
        rows: dict[str, list[float]] = {
            k: [] for k in ("pid_att", "pd_att", "pid_omega", "pd_omega", "pid_pos", "pd_pos", "pid_tau", "pd_tau")
        }
        for f in freqs:
            for law, lov in laws.items():
                sc = load_scenario("paper-helix", lov + fov + extra + (f"disturbance.omega={float(f)!r}",))
                m = compute_metrics(run_flight(sc), sc.metrics_window)
                rows[f"{law}_att"].append(m["att_rms_deg"])
                rows[f"{law}_omega"].append(m["omega_rms"])
                rows[f"{law}_pos"].append(m["pos_rms_m"])
                rows[f"{law}_tau"].append(m["tau_mean"])
            if report:
                report(
                    f"    freq sweep {fam}: omega_D = {f:.3g} rad/s: PID/PD attitude RMS "
                    f"{rows['pid_att'][-1] / rows['pd_att'][-1]:.3f}"
                )
        for q in ("att", "omega", "pos", "tau"):
            rows[f"{q}_ratio"] = [a / b for a, b in zip(rows[f"pid_{q}"], rows[f"pd_{q}"])]
        out["families"][fam] = rows
    return out


# --------------------------------------------------------------------------
# Spin-rate sweep (batch plant, attitude loop alone)
# --------------------------------------------------------------------------

#: The gain sets of the spin sweep: the scenario's (ARCHITECTURE.md section 8) and soft ones (k_DI = k_I = 0.2).
SPIN_GAINS = {"scenario": (8.0, 2.5, 0.5), "soft": (1.0, 0.4, 0.2)}
SPIN_K = (0.9, 1.0, 1.1)
#: Tracking is lost when the attitude error over the last 2 s exceeds this (deg) or the vehicle is lost.
SPIN_LOST_DEG = 5.0
SPIN_TEMPLATE: dict[str, Any] = dict(
    spin_axis=(0.3, 0.2, 1.0), nod_axis=(1.0, 0.0, 0.0), nod_amplitude=0.5, nod_rate=1.5
)
SPIN_INITIAL_AXIS = (1.0, -2.0, 0.5)
SPIN_INITIAL_DEG = 10.0


def lyapunov_bound_rate(template: TumblingAttitude, J: Array, k_I: float, k_DI: float, w_max: float = 500.0) -> float:
    """Smallest spin rate (rad/s) at which ``max_t |J Omega_d(t)|`` reaches ``2 sqrt(k_I k_DI)``.

    For the published law (8), ``dV/dt <= -(k_DI - |J Omega|^2 / (4 k_I)) |omega|^2``
    (``companion.control.attitude.lyapunov``): below this rate (on the reference,
    ``Omega = Omega_d``) ``V`` cannot grow; above it the proof gives nothing.
    """
    limit = 2.0 * math.sqrt(k_I * k_DI)
    ws = np.linspace(0.0, w_max, 5001)
    ref = BatchTumbling(template, ws)
    ts = np.linspace(0.0, 2 * math.pi / template.nu, 64, endpoint=False)
    peak = np.zeros_like(ws)
    for t in ts:
        _, om, _ = ref.sample(float(t))
        peak = np.maximum(peak, np.linalg.norm(om @ J.T, axis=1))
    above = np.flatnonzero(peak >= limit)
    return float(ws[above[0]]) if above.size else math.inf


def spin_sweep(
    airframe: Airframe,
    rates: Sequence[float],
    steps: Sequence[float],
    T: float,
    report: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Both variants x :data:`SPIN_GAINS` x ``rates`` (rad/s) tracking a tumble, at each plant/control step in ``steps``.

    Each vehicle starts :data:`SPIN_INITIAL_DEG` off the reference with
    ``omega(0) = 0``. Returns per step ``h`` and per ``(gains, variant)``: the
    ``max_last`` errors (deg), ``lost`` flags, ``holds`` flags and the critical
    rate (the smallest swept rate at which tracking is lost; ``None`` if it
    holds over the sweep) and the largest rate below it that holds.
    """
    J = airframe.inertia
    template = TumblingAttitude(
        spin_axis=SPIN_TEMPLATE["spin_axis"],
        spin_rate=1.0,
        nod_axis=SPIN_TEMPLATE["nod_axis"],
        nod_amplitude=SPIN_TEMPLATE["nod_amplitude"],
        nod_rate=SPIN_TEMPLATE["nod_rate"],
    )
    combos = [(g, v, float(w)) for g in SPIN_GAINS for v in ("paper", "corrected") for w in rates]
    n = len(combos)
    kp, kd, ki = (np.array([SPIN_GAINS[g][i] for g, _, _ in combos]) for i in range(3))
    ref = BatchTumbling(template, [w for *_, w in combos])
    ax = np.asarray(SPIN_INITIAL_AXIS, dtype=float)
    ax = ax / np.linalg.norm(ax)
    E = exp(ax * math.radians(SPIN_INITIAL_DEG))
    Rd0, Od0, _ = ref.sample(0.0)
    R0 = Rd0 @ E
    Om0 = np.einsum("ji,nj->ni", E, Od0)  # Q^T Omega_d: omega(0) = 0
    out: dict[str, Any] = {
        "rates": [float(w) for w in rates],
        "T": T,
        "lost_deg": SPIN_LOST_DEG,
        "initial_deg": SPIN_INITIAL_DEG,
        "gains": {g: dict(zip(("k_P", "k_D", "k_I"), v)) for g, v in SPIN_GAINS.items()},
        "bound_rate": {g: lyapunov_bound_rate(template, J, v[2], v[1] - v[2]) for g, v in SPIN_GAINS.items()},
        "by_step": {},
    }
    for h in steps:
        ctrl = BatchGeometricPID(J, n, SPIN_K, kp, kd, ki, np.array([v == "corrected" for _, v, _ in combos]))
        run = simulate_attitude_batch(
            airframe, ctrl, ref.sample, R0, Om0, float(h), T, record_every=max(1, int(round(0.05 / h)))
        )
        res: dict[str, Any] = {}
        for g in SPIN_GAINS:
            for v in ("paper", "corrected"):
                idx = [i for i, c in enumerate(combos) if c[0] == g and c[1] == v]
                ml = run.max_last[idx]
                lost = run.lost[idx]
                holds = (~lost) & (ml <= SPIN_LOST_DEG)
                fail = np.flatnonzero(~holds)
                crit = float(rates[fail[0]]) if fail.size else None
                ok_below = [float(rates[i]) for i in range(fail[0] if fail.size else len(rates)) if holds[i]]
                res[f"{g}/{v}"] = {
                    "max_last_deg": ml.tolist(),
                    "lost": lost.tolist(),
                    "holds": holds.tolist(),
                    "critical_rate": crit,
                    "holds_up_to": ok_below[-1] if ok_below else None,
                }
        key = f"h={float(h):g}"
        out["by_step"][key] = {"h": float(h), "results": res, "wall_s": run.wall}
        if report:
            crits = ", ".join(f"{k}: {v['critical_rate']}" for k, v in res.items())
            report(f"    spin sweep h = {h:g} s ({n} vehicles, {run.wall:.1f} s): critical rates {crits}")
    return out


# --------------------------------------------------------------------------
# Large initial attitude errors (batch plant)
# --------------------------------------------------------------------------


def large_angle_sweep(
    airframe: Airframe,
    gains: Any,
    angles_deg: Sequence[float],
    n_random_axes: int,
    T: float,
    h: float = 0.01,
    seed: int = 180,
    settle_deg: float = 1.0,
    report: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Regulation to ``R_d = I`` from rest at every angle about the 3 principal axes and ``n_random_axes`` random ones.

    Both variants, the scenario's gains, no disturbance, ``h`` the paper's step.
    "Converged": the error is below ``settle_deg`` at ``T`` and stays so after
    the settling time. Returns per variant and angle the counts and times, the
    principal-axis 180 deg cases (the critical points of ``<K, I - Q>``)
    separately, and ``curves`` (error against time for the figure, random axes).
    """
    rng = np.random.default_rng(seed)
    axes = np.vstack([np.eye(3), rng.normal(size=(n_random_axes, 3))])
    axes = axes / np.linalg.norm(axes, axis=1)[:, None]
    combos = [(v, float(a), i) for v in ("paper", "corrected") for a in angles_deg for i in range(len(axes))]
    n = len(combos)
    R0 = exp_batch(np.stack([axes[i] * math.radians(a) for _, a, i in combos]))
    ctrl = BatchGeometricPID(
        airframe.inertia,
        n,
        gains.K,
        gains.k_P,
        gains.k_D,
        gains.k_I,
        np.array([v == "corrected" for v, _, _ in combos]),
    )
    eye, zero = np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3))
    run = simulate_attitude_batch(
        airframe,
        ctrl,
        lambda t: (eye, zero, zero),
        R0,
        zero,
        h,
        T,
        settle_deg=settle_deg,
        record_every=max(1, int(round(0.02 / h))),
    )
    out: dict[str, Any] = {
        "angles_deg": [float(a) for a in angles_deg],
        "n_axes": len(axes),
        "n_random_axes": int(n_random_axes),
        "T": T,
        "h": h,
        "settle_deg": settle_deg,
        "n_runs": n,
        "variants": {},
        "wall_s": run.wall,
    }
    for v in ("paper", "corrected"):
        per: list[dict[str, Any]] = []
        for a in angles_deg:
            idx = [k for k, c in enumerate(combos) if c[0] == v and c[1] == float(a)]
            st = run.settle_time[idx]
            conv = np.isfinite(st)
            generic = [k for k in range(len(idx)) if not (k < 3 and float(a) == 180.0)]
            per.append(
                {
                    "angle_deg": float(a),
                    "n": len(idx),
                    "converged": int(conv.sum()),
                    "settle_max_s": float(st[conv].max()) if conv.any() else None,
                    "settle_median_s": float(np.median(st[conv])) if conv.any() else None,
                    "generic_converged": int(conv[generic].sum()),
                    "generic_n": len(generic),
                    "generic_settle_max_s": float(np.max(st[generic][conv[generic]])) if conv[generic].any() else None,
                    "principal_settle_s": [None if not math.isfinite(x) else float(x) for x in st[:3]],
                }
            )
        tot = sum(p["n"] for p in per)
        convd = sum(p["converged"] for p in per)
        gen = [p for p in per]
        out["variants"][v] = {
            "per_angle": per,
            "total": tot,
            "converged": convd,
            "generic_total": sum(p["generic_n"] for p in gen),
            "generic_converged": sum(p["generic_converged"] for p in gen),
            "settle_max_generic_s": max((p["generic_settle_max_s"] or 0.0) for p in gen),
            "critical_180_settle_s": next((p["principal_settle_s"] for p in per if p["angle_deg"] == 180.0), None),
        }
    # curves for the figure: the corrected variant, random axis 0 and the 3 principal axes, every angle
    curves = {}
    for k, (v, a, i) in enumerate(combos):
        if v == "corrected" and i in (0, 1, 2, 3):
            curves[f"{a:g}/{i}"] = run.err_deg[k].tolist()
    out["curves"] = {"t": run.t.tolist(), "err_deg": curves}
    out["settle_all"] = {
        v: [
            [None if not math.isfinite(run.settle_time[k]) else float(run.settle_time[k]), a, i]
            for k, (vv, a, i) in enumerate(combos)
            if vv == v
        ]
        for v in ("paper", "corrected")
    }
    if report:
        for v in ("paper", "corrected"):
            d = out["variants"][v]
            report(
                f"    large angle {v}: {d['converged']}/{d['total']} converged within {T:g} s "
                f"({n} vehicles, {run.wall:.1f} s)"
            )
    return out


def freq_summary(fs: dict[str, Any], paper_omega: float = math.pi) -> dict[str, Any]:
    """Per family: min/max attitude ratio and their frequencies, the ratio at ``paper_omega`` (nearest swept),
    and the first frequency where the ratio crosses 1 (log-linear interpolation; ``None`` if it does not)."""
    f = np.asarray(fs["freqs"], dtype=float)
    out: dict[str, Any] = {}
    for fam, rows in fs["families"].items():
        r = np.asarray(rows["att_ratio"], dtype=float)
        cross = None
        for i in range(len(r) - 1):
            if r[i] < 1.0 <= r[i + 1]:
                a, b = math.log(r[i]), math.log(r[i + 1])
                x = math.log(f[i]) + (0.0 - a) / (b - a) * (math.log(f[i + 1]) - math.log(f[i]))
                cross = math.exp(x)
                break
        ip = int(np.argmin(np.abs(np.log(f / paper_omega))))
        out[fam] = {
            "min_ratio": float(r.min()),
            "min_freq": float(f[int(np.argmin(r))]),
            "max_ratio": float(r.max()),
            "max_freq": float(f[int(np.argmax(r))]),
            "ratio_at_paper": float(r[ip]),
            "paper_freq": float(f[ip]),
            "first_freq": float(f[0]),
            "ratio_first": float(r[0]),
            "last_freq": float(f[-1]),
            "ratio_last": float(r[-1]),
            "crossing_freq": cross,
        }
    return out
