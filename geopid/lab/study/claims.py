r"""The paper's claims (and the study's own findings), each as a number, a rule and a verdict.

Every claim is computed from ``metrics.json``'s numbers only (:func:`evaluate_claims`
takes the metrics dict, nothing else), so the test can recompute it and the
report only states what the numbers say. A claim is a dict::

    {"id": "C1", "topic": ..., "source": paper figure/section, "claim": the paper's words (short),
     "measure": what is computed, "value": float, "rule": "< 0.5", "threshold": 0.5,
     "op": "<" | ">" | "<=" | ">=" | "in" | "==", "verdict": "holds" | "does not hold"}

Thresholds (a reading of the paper's words; the report shows them beside each verdict):

* "significantly better" (attitude, rate, position): PID/PD RMS ratio < 0.5;
* "much more control effort" for the PD: PD/PID mean ``|tau|`` > 1.5;
* "rapid oscillations" of the PD torque, "negligible" for the PID: PD/PID std of
  ``d|tau|/dt`` > 2;
* "similar profile" with and without ``D``: whole-flight attitude RMS ratio in [0.8, 1.25];
* "omega converges to zero" under ``D``: steady RMS ``|omega|`` < 1e-4 rad/s;
* "diverges": ARCHITECTURE.md section 8's ``diverged`` flag;
* dV/dt "=" the paper's (20): relative residual < 1e-3 (the numerics resolve ~1e-5);
* V non-increasing: largest numerical dV/dt <= 1e-6 W (the runs' numerical noise is ~1e-7 W);
* almost-global: every initial condition but the critical points converges;
* Lemma 1: relative error < 1e-5; structure preserving (orthogonality): < 1e-10;
  energy conserved ("variational integrator"): relative drift < 1e-6.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Any

OPS: dict[str, Callable[[Any, Any], bool]] = {
    "<": operator.lt,
    ">": operator.gt,
    "<=": operator.le,
    ">=": operator.ge,
    "==": operator.eq,
    "in": lambda v, t: t[0] <= v <= t[1],
}

HOLDS, FAILS = "holds", "does not hold"


def verdict(value: Any, op: str, threshold: Any) -> str:
    """``"holds"`` if ``value op threshold`` (NaN or a missing value never holds), else ``"does not hold"``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return FAILS
    return HOLDS if OPS[op](value, threshold) else FAILS


def _rule(op: str, thr: Any) -> str:
    if op == "in":
        return f"in [{thr[0]:g}, {thr[1]:g}]"
    if isinstance(thr, bool):
        return f"{op} {str(thr).lower()}"
    return f"{op} {thr:g}"


def _claim(
    cid: str, topic: str, source: str, claim: str, measure: str, value: Any, op: str, thr: Any, paper: bool = True
) -> dict[str, Any]:
    return {
        "id": cid,
        "topic": topic,
        "source": source,
        "claim": claim,
        "measure": measure,
        "value": value,
        "op": op,
        "threshold": list(thr) if isinstance(thr, tuple) else thr,
        "rule": _rule(op, thr),
        "verdict": verdict(value, op, thr),
        "paper_claim": paper,
    }


def evaluate_claims(m: dict[str, Any]) -> list[dict[str, Any]]:
    """All claims of the study from the metrics dict ``m`` (the content of ``metrics.json``)."""
    c = m["cases"]
    pid, pd, nod = c["pid_dist"], c["pd_dist"], c["pid_nodist"]
    vd = m["vdot"]["continuous"]
    la = m["large_angle"]["variants"]
    integ = m["integrators"]
    spin = m["spin"]["by_step"]
    out = [
        _claim(
            "C1",
            "PID vs PD",
            "Figs. 7, 10, 12; sec. 5.3",
            "the PID tracks the attitude significantly better than the PD under D",
            "att_rms_deg(pid_dist) / att_rms_deg(pd_dist)",
            _div(pid["att_rms_deg"], pd["att_rms_deg"]),
            "<",
            0.5,
        ),
        _claim(
            "C2",
            "PID vs PD",
            "Figs. 7, 10",
            "the PD's omega oscillates with noticeable amplitude, the PID's converges",
            "omega_rms(pid_dist) / omega_rms(pd_dist)",
            _div(pid["omega_rms"], pd["omega_rms"]),
            "<",
            0.5,
        ),
        _claim(
            "C3",
            "PID vs PD",
            "sec. 5.3 (summary)",
            "the PID tracks the same trajectory better",
            "pos_rms_m(pid_dist) / pos_rms_m(pd_dist)",
            _div(pid["pos_rms_m"], pd["pos_rms_m"]),
            "<",
            0.5,
        ),
        _claim(
            "C4",
            "PID vs PD",
            "Figs. 9, 11",
            "the PD needs much more control effort",
            "tau_mean(pd_dist) / tau_mean(pid_dist)",
            _div(pd["tau_mean"], pid["tau_mean"]),
            ">",
            1.5,
        ),
        _claim(
            "C5",
            "PID vs PD",
            "Figs. 9, 11",
            "the PD torque oscillates rapidly, the PID's oscillations are negligible",
            "tau_rate_std(pd_dist) / tau_rate_std(pid_dist)",
            _div(pd["tau_rate_std"], pid["tau_rate_std"]),
            ">",
            2.0,
        ),
        _claim(
            "C6",
            "PID with and without D",
            "Figs. 7 vs 13, 9 vs 14; sec. 5.4",
            "with D the PID's performance is similar (slightly degraded) to D = 0",
            "att_rms_full_deg(pid_dist) / att_rms_full_deg(pid_nodist)",
            _div(pid["att_rms_full_deg"], nod["att_rms_full_deg"]),
            "in",
            (0.8, 1.25),
        ),
        _claim(
            "C7",
            "PID with and without D",
            "Fig. 7",
            "under D the components of omega converge asymptotically to zero",
            "omega_rms(pid_dist) (rad/s)",
            pid["omega_rms"],
            "<",
            1e-4,
        ),
        _claim(
            "C8",
            "classic PID",
            "Figs. 15-18; sec. 5.5",
            "the classic (non-geometric) PID diverges (yaw error wrapped)",
            "diverged(euler_pid_dist)",
            bool(c["euler_pid_dist"]["diverged"]),
            "==",
            True,
        ),
        _claim(
            "C9",
            "classic PID",
            "Figs. 15-18; sec. 5.5",
            "the classic (non-geometric) PID diverges (yaw error not wrapped)",
            "diverged(euler_pid_unwrapped_dist)",
            bool(c["euler_pid_unwrapped_dist"]["diverged"]),
            "==",
            True,
        ),
        _claim(
            "C10",
            "Lyapunov",
            "Theorem 1, eq. (20)",
            "dV/dt = -k_DI|omega|^2 - k_I|F_I - omega|^2 for the law (8)",
            "rel. residual of numerical dV/dt vs (20), paper variant, continuous run",
            vd["paper"]["rel_resid_paper_formula"],
            "<",
            1e-3,
        ),
        _claim(
            "C11",
            "Lyapunov",
            "Theorem 1, eq. (20)",
            "V is non-increasing under the law (8) for any gains with k_D > k_I",
            "max numerical dV/dt (W), paper variant, soft gains, fast tumble",
            vd["paper_soft"]["vdot_max"],
            "<=",
            1e-6,
        ),
        _claim(
            "C12",
            "almost-global",
            "Theorem 1; abstract",
            "almost global asymptotic stability",
            "converged / total from rest, all generic initial errors up to 180 deg, both variants",
            min(la[v]["generic_converged"] / la[v]["generic_total"] for v in ("paper", "corrected")),
            "==",
            1.0,
        ),
        _claim(
            "C13",
            "Lemma 1",
            "Lemma 1",
            "d/dt <K, I - Q> = omega^T S_K(Q)",
            "rel. error along the continuous run",
            m["lemma1_rel_err"],
            "<",
            1e-5,
        ),
        _claim(
            "C14",
            "integrators",
            "sec. 5.1",
            "the discretisation keeps R on SO(3) without re-projection",
            "max |R^T R - I| of the paper's scheme, torque-free tumble",
            integ["paper"]["ortho_drift_max"],
            "<",
            1e-10,
        ),
        _claim(
            "C15",
            "integrators",
            "sec. 5.1",
            "the paper's scheme is a Lie group variational integrator (conserves energy)",
            "max relative energy drift of the paper's scheme, torque-free tumble",
            integ["paper"]["energy_drift_max"],
            "<",
            1e-6,
        ),
        _claim(
            "F1",
            "spin (beyond)",
            "study",
            "the corrected variant tracks a fast tumble at least as fast as the paper variant",
            "min over gains and steps of critical rate(corrected) / critical rate(paper)",
            min(
                _ratio(_crit(spin[s]["results"][f"{g}/corrected"]), _crit(spin[s]["results"][f"{g}/paper"]))
                for s in spin
                for g in m["spin"]["gains"]
            ),
            ">=",
            1.0,
            paper=False,
        ),
        _claim(
            "F2",
            "PX4 (beyond)",
            "study",
            "the geometric PID tracks attitude better than the PX4-style cascade",
            "att_rms_deg(pid_dist) / att_rms_deg(px4_cascade_dist)",
            _div(pid["att_rms_deg"], c["px4_cascade_dist"]["att_rms_deg"]),
            "<",
            1.0,
            paper=False,
        ),
        _claim(
            "F3",
            "frequency (beyond)",
            "study",
            "the PID's advantage over the PD (sinusoid only) vanishes at high disturbance frequency",
            "PID/PD attitude RMS ratio at the highest swept frequency, sine-only D",
            m["freq_sweep"]["families"]["sine_only"]["att_ratio"][-1],
            ">",
            0.9,
            paper=False,
        ),
    ]
    return out


def _crit(res: dict[str, Any]) -> float:
    """The critical rate of a spin result, or +inf if tracking held over the whole sweep."""
    v = res["critical_rate"]
    return math.inf if v is None else float(v)


def _ratio(a: float, b: float) -> float:
    """``a / b`` with ``inf / inf = 1`` (both held over the whole sweep)."""
    return 1.0 if a == b else a / b


def _div(a: Any, b: Any) -> float:
    """``a / b``; NaN if either is missing (a diverged run's NaN metric is ``null`` in the JSON) or ``b == 0``."""
    if a is None or b is None or b == 0:
        return math.nan
    return float(a) / float(b)
