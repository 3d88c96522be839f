"""The paper study (``scripts/paper_study.py --quick``): its numbers, its verdicts, its figures, its report.

The study is run once (module fixture) into a temporary directory. Then:

* every key of the schema is in ``metrics.json`` (every case with ARCHITECTURE.md section 8's metrics);
* every claim's verdict is recomputed here from the raw numbers with this
  file's own reading of the claim (:data:`CLAIMS`) and must equal the one in
  ``metrics.json`` and the one the report's table and text state;
* the verdicts follow the numbers: changing a number flips the verdict and the
  rendered report's wording (so nothing is typed);
* the PNGs exist, are valid images of a sensible size and are shown in the report;
* the study's own pieces: the vectorised geometric PID
  (``companion.control.attitude.geometric_pid_batch``, tested equal to the scalar law in
  ``tests/companion/test_geometric_pid_batch.py``) flies the batch plant as the
  scalar law flies the single plant; the batch tumbling reference equals
  ``TumblingAttitude``; the study's RK4 is fourth order.
"""

from __future__ import annotations

import copy
import json
import math
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.control.attitude import GeometricPID
from companion.control.attitude_reference import TumblingAttitude
from geopid.scenario import load_scenario
from geopid.so3 import exp
from mixer.airframe import default_airframe
from sim_bridge.plant import Quadrotor
from sim_bridge.plant.batch import BatchQuadrotor, BatchState

ROOT = Path(__file__).resolve().parents[3]
SCRIPT = ROOT / "scripts" / "paper_study.py"

CASE_NAMES = (
    "pid_dist",
    "pid_corrected_dist",
    "pd_dist",
    "pid_nodist",
    "euler_pid_dist",
    "euler_pid_unwrapped_dist",
    "px4_cascade_dist",
)
CASE_KEYS = ("att_rms_deg", "att_max_deg", "omega_rms", "pos_rms_m", "tau_mean", "tau_max", "diverged")
TOP_KEYS = (
    "cases",
    "lemma1_rel_err",
    "vdot",
    "spin",
    "large_angle",
    "integrators",
    "freq_sweep",
    "claims",
    "figures",
    "meta",
    "euler_seam",
    "disturbance",
)
FIGURES = (
    "disturbance.png",
    "case_pid_dist.png",
    "case_pd_dist.png",
    "case_pid_nodist.png",
    "case_euler_pid.png",
    "pid_vs_pd.png",
    "euler_seam.png",
    "freq_sweep.png",
    "spin.png",
    "lyapunov.png",
    "large_angle.png",
    "integrators.png",
    "px4_vs_pid.png",
)


def _c(m: dict, name: str, key: str) -> float:
    return m["cases"][name][key]


def _crit(res: dict) -> float:
    return math.inf if res["critical_rate"] is None else res["critical_rate"]


def _spin_ratio(m: dict) -> float:
    out = math.inf
    for blk in m["spin"]["by_step"].values():
        for g in m["spin"]["gains"]:
            a, b = _crit(blk["results"][f"{g}/corrected"]), _crit(blk["results"][f"{g}/paper"])
            out = min(out, 1.0 if a == b else a / b)
    return out


# This test's own reading of each claim: id -> (value from the metrics, predicate on the value).
CLAIMS: dict[str, tuple[Callable[[dict], Any], Callable[[Any], bool]]] = {
    "C1": (lambda m: _c(m, "pid_dist", "att_rms_deg") / _c(m, "pd_dist", "att_rms_deg"), lambda v: v < 0.5),
    "C2": (lambda m: _c(m, "pid_dist", "omega_rms") / _c(m, "pd_dist", "omega_rms"), lambda v: v < 0.5),
    "C3": (lambda m: _c(m, "pid_dist", "pos_rms_m") / _c(m, "pd_dist", "pos_rms_m"), lambda v: v < 0.5),
    "C4": (lambda m: _c(m, "pd_dist", "tau_mean") / _c(m, "pid_dist", "tau_mean"), lambda v: v > 1.5),
    "C5": (lambda m: _c(m, "pd_dist", "tau_rate_std") / _c(m, "pid_dist", "tau_rate_std"), lambda v: v > 2.0),
    "C6": (
        lambda m: _c(m, "pid_dist", "att_rms_full_deg") / _c(m, "pid_nodist", "att_rms_full_deg"),
        lambda v: 0.8 <= v <= 1.25,
    ),
    "C7": (lambda m: _c(m, "pid_dist", "omega_rms"), lambda v: v < 1e-4),
    "C8": (lambda m: _c(m, "euler_pid_dist", "diverged"), lambda v: v is True),
    "C9": (lambda m: _c(m, "euler_pid_unwrapped_dist", "diverged"), lambda v: v is True),
    "C10": (lambda m: m["vdot"]["continuous"]["paper"]["rel_resid_paper_formula"], lambda v: v < 1e-3),
    "C11": (lambda m: m["vdot"]["continuous"]["paper_soft"]["vdot_max"], lambda v: v <= 1e-6),
    "C12": (
        lambda m: min(
            m["large_angle"]["variants"][v]["generic_converged"] / m["large_angle"]["variants"][v]["generic_total"]
            for v in ("paper", "corrected")
        ),
        lambda v: v == 1.0,
    ),
    "C13": (lambda m: m["lemma1_rel_err"], lambda v: v < 1e-5),
    "C14": (lambda m: m["integrators"]["paper"]["ortho_drift_max"], lambda v: v < 1e-10),
    "C15": (lambda m: m["integrators"]["paper"]["energy_drift_max"], lambda v: v < 1e-6),
    "F1": (_spin_ratio, lambda v: v >= 1.0),
    "F2": (lambda m: _c(m, "pid_dist", "att_rms_deg") / _c(m, "px4_cascade_dist", "att_rms_deg"), lambda v: v < 1.0),
    "F3": (lambda m: m["freq_sweep"]["families"]["sine_only"]["att_ratio"][-1], lambda v: v > 0.9),
}


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str, str]:
    out = tmp_path_factory.mktemp("paper_study")
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(out), "--quick"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    return out, metrics, (out / "report.md").read_text(), proc.stderr


# --------------------------------------------------------------------------
# the run and its files
# --------------------------------------------------------------------------


def test_progress_is_shown(study: tuple[Path, dict, str, str]) -> None:
    _, m, _, stderr = study
    steps = re.findall(r"^\[(\d+)/(\d+)\] ", stderr, flags=re.M)
    assert steps and int(steps[-1][0]) == int(steps[-1][1])  # counted to the end
    assert "done in" in stderr
    assert m["meta"]["quick"] is True
    print(f"quick study: {m['meta']['total_s']:.1f} s; steps {m['meta']['timings_s']}")


def test_all_keys_present(study: tuple[Path, dict, str, str]) -> None:
    _, m, _, _ = study
    for k in TOP_KEYS:
        assert k in m, k
    for name in CASE_NAMES:
        case = m["cases"][name]
        for k in CASE_KEYS:
            assert k in case, (name, k)
        assert isinstance(case["diverged"], bool)
        for k in CASE_KEYS[:-1]:
            assert isinstance(case[k], float) and case[k] >= 0.0, (name, k, case[k])
    for v in ("paper", "corrected", "paper_soft", "corrected_soft", "corrected_dist"):
        assert {"max_resid_paper_formula", "max_resid_corrected_formula", "vdot_max"} <= set(m["vdot"]["continuous"][v])
    for v in ("paper", "corrected"):
        assert {"max_resid_paper_formula", "max_resid_corrected_formula"} <= set(m["vdot"]["flight"][v])
        assert {"total", "converged", "generic_total", "generic_converged"} <= set(m["large_angle"]["variants"][v])
    for blk in m["spin"]["by_step"].values():
        assert set(blk["results"]) == {f"{g}/{v}" for g in ("scenario", "soft") for v in ("paper", "corrected")}
        for r in blk["results"].values():
            assert "critical_rate" in r and len(r["max_last_deg"]) == len(m["spin"]["rates"])
    for n in ("paper", "lgvi", "rk4"):
        assert {"energy_drift_max", "momentum_drift_max", "ortho_drift_max", "us_per_step"} <= set(m["integrators"][n])
        assert m["integrators"][n]["us_per_step"] > 0
    for fam in ("full", "sine_only"):
        assert len(m["freq_sweep"]["families"][fam]["att_ratio"]) == len(m["freq_sweep"]["freqs"])
    assert {c["id"] for c in m["claims"]} == set(CLAIMS)


def test_pngs_are_valid_images_shown_in_the_report(study: tuple[Path, dict, str, str]) -> None:
    import matplotlib.pyplot as plt

    out, m, report, _ = study
    assert set(FIGURES) <= set(m["figures"])
    for name in FIGURES:
        path = out / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        img = plt.imread(path)
        assert img.shape[0] >= 300 and img.shape[1] >= 600, (name, img.shape)
        assert float(np.std(img[..., :3])) > 0.01, f"{name} is blank"  # something is drawn
        assert f"]({name})" in report, f"{name} not shown in report.md"
        assert m["figures"][name] in report  # its caption


# --------------------------------------------------------------------------
# verdicts: recomputed here, stated by the report
# --------------------------------------------------------------------------


def _row(report: str, cid: str) -> str:
    rows = [ln for ln in report.splitlines() if ln.startswith(f"| {cid} |")]
    assert len(rows) == 1, f"claim {cid}: {len(rows)} table rows"
    return rows[0]


def test_verdicts_recomputed_from_the_numbers(study: tuple[Path, dict, str, str]) -> None:
    _, m, report, _ = study
    claims = {c["id"]: c for c in m["claims"]}
    for cid, (value_of, pred) in CLAIMS.items():
        value = value_of(m)
        expected = "holds" if pred(value) else "does not hold"
        got = claims[cid]
        if isinstance(value, bool):
            assert got["value"] is value, cid
        else:
            assert got["value"] == pytest.approx(value, rel=1e-12), cid
        assert got["verdict"] == expected, f"{cid}: metrics say {got['verdict']}, the numbers say {expected}"
        row = _row(report, cid)
        assert row.rstrip().endswith(f"| **{expected}** |"), row
        # the text of the report states it too, next to the claim's id
        assert re.search(rf"\b{cid} \*\*{re.escape(expected)}\*\*", report), f"{cid}: verdict not stated in the text"
    held = sum(c["verdict"] == "holds" for c in m["claims"] if c["paper_claim"])
    n = sum(1 for c in m["claims"] if c["paper_claim"])
    assert f"Of the {n} paper claims checked, {held} hold and {n - held} do not" in report


def test_known_findings(study: tuple[Path, dict, str, str]) -> None:
    """What the study is for, as numbers: these are the facts the report is built on."""
    _, m, report, _ = study
    c = m["cases"]
    # the PID beats the PD under D, but with the same effort (the paper's "much more effort" fails)
    assert c["pid_dist"]["att_rms_deg"] < 0.5 * c["pd_dist"]["att_rms_deg"]
    assert c["pd_dist"]["tau_mean"] / c["pid_dist"]["tau_mean"] == pytest.approx(1.0, abs=0.05)
    # the Euler PID without wrapping: large torque spikes at the yaw seam, recovered, not diverged
    seam = m["euler_seam"]["unwrapped"]
    assert seam["n_spikes"] >= 1 and seam["tau_peak"] > 50.0 and seam["recovery_max_s"] is not None
    assert not c["euler_pid_unwrapped_dist"]["diverged"]
    assert f"spikes to {_g(max(w['tau_peak'] for w in seam['wraps']))} N m" in report
    # the dropped term: the paper's (20) misses the paper law's dV/dt, the corrected formula does not
    v = m["vdot"]["continuous"]
    assert v["paper"]["rel_resid_corrected_formula"] < 1e-3 < v["paper"]["rel_resid_paper_formula"]
    assert v["corrected"]["rel_resid_paper_formula"] < 1e-3
    assert v["paper"]["max_resid_paper_formula"] == pytest.approx(v["paper"]["max_dropped_term"], rel=1e-2)
    # integrators: LGVI conserves energy, the paper's scheme does not, RK4 leaves SO(3)
    it = m["integrators"]
    assert it["lgvi"]["energy_drift_max"] < 1e-9 < it["paper"]["energy_drift_max"]
    assert it["rk4"]["ortho_drift_max"] > 1e3 * it["paper"]["ortho_drift_max"]
    assert f"{100 * it['paper']['energy_drift_max']:.3g} %" in report


def _g(x: float) -> str:
    from geopid.lab.study.report import g

    return g(x)


def test_verdicts_and_sentences_follow_the_numbers(study: tuple[Path, dict, str, str]) -> None:
    """Change the numbers, and the verdicts and the report's words change with them (nothing is typed)."""
    from geopid.lab.study.claims import evaluate_claims
    from geopid.lab.study.report import render

    _, m, report, _ = study
    sc = load_scenario("paper-helix")
    alt = copy.deepcopy(m)
    alt["cases"]["pd_dist"]["tau_mean"] = 3.0 * m["cases"]["pid_dist"]["tau_mean"]  # the PD now needs 3x the effort
    alt["cases"]["euler_pid_unwrapped_dist"]["diverged"] = True
    alt["claims"] = evaluate_claims(alt)
    verdicts = {c["id"]: c["verdict"] for c in alt["claims"]}
    assert verdicts["C4"] == "holds" and verdicts["C9"] == "holds"
    orig = {c["id"]: c["verdict"] for c in m["claims"]}
    assert all(verdicts[k] == orig[k] for k in orig if k not in ("C4", "C9"))
    text = render(alt, sc)
    assert _row(text, "C4").endswith("| **holds** |")
    assert "C4 **holds**" in text and "C4 **does not hold**" not in text
    assert "practically the same" not in text.split("### PID with and without")[0].split("### PID against PD")[1]
    assert "C4 **does not hold**" in report  # the measured run: effort equal, the claim fails


# --------------------------------------------------------------------------
# the study's own pieces
# --------------------------------------------------------------------------

AF = default_airframe()
G = load_scenario("paper-helix").control.attitude_gains


def test_batch_closed_loop_matches_scalar_closed_loop() -> None:
    """The sweeps' loop (batch plant + batch law) == the single plant + scalar law, vehicle by vehicle."""
    from companion.control.attitude.geometric_pid_batch import BatchGeometricPID
    from geopid.lab.study.sweeps import BatchTumbling

    tmpl = TumblingAttitude((0.3, 0.2, 1.0), 1.0, (1.0, 0.0, 0.0), 0.5, 1.5)
    rates = np.array([2.0, 12.0, 30.0])
    ref = BatchTumbling(tmpl, rates)
    n, h = 3, 0.01
    Rd0, Od0, _ = ref.sample(0.0)
    R0 = Rd0 @ exp(np.array([0.3, -0.2, 0.1]))
    plant = BatchQuadrotor(AF, n, motor_time_constant=0.0, ground=False)
    s = BatchState(0.0, np.tile([0.0, 0.0, -50.0], (n, 1)), np.zeros((n, 3)), R0, Od0, np.zeros((n, 4)))
    ctrl = BatchGeometricPID(AF.inertia, n, G.K, G.k_P, G.k_D, G.k_I, [False, True, False])
    singles = [Quadrotor(AF, motor_time_constant=0.0, ground=False) for _ in range(n)]
    ss = [q.initial_state((0.0, 0.0, -50.0), R=R0[i], omega=Od0[i]) for i, q in enumerate(singles)]
    laws = [GeometricPID(AF.inertia, G.K, G.k_P, G.k_D, G.k_I, variant=v) for v in ("paper", "corrected", "paper")]
    refs = [TumblingAttitude((0.3, 0.2, 1.0), w, (1.0, 0.0, 0.0), 0.5, 1.5) for w in rates]
    for k in range(200):
        Rd, Od, dOd = ref.sample(k * h)
        tau = ctrl.update(s.R, s.omega, Rd, Od, dOd, h)
        s = plant.step_wrench(s, np.full(n, AF.weight), tau, h)
        for i in range(n):
            ti = laws[i].update(ss[i].R, ss[i].omega, refs[i].sample(k * h), h)
            ss[i] = singles[i].step_wrench(ss[i], AF.weight, ti, h)
    for i in range(n):
        assert np.allclose(s.R[i], ss[i].R, atol=1e-9) and np.allclose(s.omega[i], ss[i].omega, atol=1e-8)


def test_batch_tumbling_equals_tumbling_attitude() -> None:
    from geopid.lab.study.sweeps import BatchTumbling

    tmpl = TumblingAttitude((0.3, 0.2, 1.0), 1.0, (1.0, 0.0, 0.0), 0.5, 1.5, R0=exp(np.array([0.1, 0.2, 0.3])))
    rates = [0.5, 7.0, 80.0]
    b = BatchTumbling(tmpl, rates)
    for t in (0.0, 0.37, 2.9):
        R, om, dom = b.sample(t)
        for i, w in enumerate(rates):
            one = TumblingAttitude((0.3, 0.2, 1.0), w, (1.0, 0.0, 0.0), 0.5, 1.5, R0=tmpl.R0).sample(t)
            assert np.allclose(R[i], one.R_d, atol=1e-12)
            assert np.allclose(om[i], one.Omega_d, atol=1e-12) and np.allclose(dom[i], one.dOmega_d, atol=1e-10)


def test_rk4_is_fourth_order_and_paper_scheme_first_order() -> None:
    """Global error at T = 1 s against a fine RK4 run: halving h divides RK4's by ~16, the paper scheme's by ~2."""
    from geopid.lab.study.integrators import J_PAPER, OMEGA0, RigidBodyRK4
    from sim_bridge.plant.rotation import PaperExplicit

    def run(integ: Any, h: float) -> np.ndarray:
        r, w = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0), OMEGA0
        for _ in range(int(round(1.0 / h))):
            r, w = integ.step_floats(r, w, (0.0, 0.0, 0.0), h)
        return np.concatenate((np.array(r), np.array(w)))

    rk = RigidBodyRK4(J_PAPER)
    ref = run(rk, 1e-4)
    e1, e2 = (np.linalg.norm(run(rk, h) - ref) for h in (0.02, 0.01))
    assert 12.0 < e1 / e2 < 20.0
    pe = PaperExplicit(J_PAPER)
    p1, p2 = (np.linalg.norm(run(pe, h) - ref) for h in (0.02, 0.01))
    assert 1.6 < p1 / p2 < 2.4


def test_docs_carry_the_schema() -> None:
    """docs/paper_study.md documents the same schema as the report (one source: study.report.SCHEMA)."""
    from geopid.lab.study.report import SCHEMA

    assert SCHEMA in (ROOT / "docs" / "paper_study.md").read_text()
