"""The paper study (``scripts/paper_study.py``): cases, sweeps, figures and the generated report.

Modules:

* :mod:`study.cases` -- the paper's simulations (section 5) as offline flights on paper-helix.
* :mod:`study.sweeps` -- disturbance frequency, spin rate and large-angle sweeps (with
  ``companion.control.attitude.geometric_pid_batch``, the law vectorised over N vehicles).
* :mod:`study.lyap` -- Lemma 1 and the Lyapunov derivative along a continuous-time run.
* :mod:`study.integrators` -- RK4 for the rigid body and the torque-free integrator comparison.
* :mod:`study.claims` -- the claims, their numbers and verdicts (pure functions of the metrics).
* :mod:`study.figures` -- the PNG figures.
* :mod:`study.report` -- ``report.md``, every sentence generated from the numbers.

Paper equation numbers are the ones its LaTeX source produces (as the attitude
package's docstrings): (3) ``Q``, (4) ``omega``, (6) ``S_K``, (7) the integrator,
(8) = (17) the torque, (9)-(10) ``V``, (19)-(20) its claimed ``dV/dt``, (21)
the disturbed dynamics, (22)-(23) Theorem 2. ARCHITECTURE.md section 3 numbers the
integrator (10) and the torque (11)/(18).
"""
