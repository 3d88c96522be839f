"""Figure 3: one controller step (reference + position loop + geometric PID + mixer).

The states are those of a recorded offline paper-helix flight (motors
actuation, 100 Hz control), replayed in order through fresh controllers, so
each timed call does what it does in flight (the integrator, the ``Omega_d``
finite difference and the allocator's desaturation see real inputs). Two of ours:

* ``controller.stack``: what the companion runs per tick,
  ``Reference.sample(t)`` + ``companion.control_stack.ControlStack.step``
  (position loop, finite-difference ``Omega_d``, GeometricPID, Allocator, and
  the stack's own error bookkeeping);
* ``controller.composite``: the same modules called directly, as
  ``geopid/lab/offline.py`` does (no bookkeeping): the floor the modules set.

Baseline: rotorpy's ``SE3Control.update(t, state, flat_output)`` on its own
recorded closed-loop flight (:mod:`bench_lib.rotorpy_side`).

The per-module breakdown times each call of the composite separately
(``perf_counter_ns`` around each, about 0.1 us of overhead per call).
"""

from __future__ import annotations

import time
from typing import Any

from geopid.lab.bench import rotorpy_side
from geopid.lab.bench.core import ROTORPY_MISSING, Row, calibrate, log, median, paired_rates, profile_top, spread

H = 0.01


PART_KEYS = (
    "reference_sample",
    "positioncontroller_update",
    "finitedifferenceattitudereference_update",
    "geometricpid_update",
    "allocator_allocate",
)
PART_LABELS = {
    "reference_sample": "Reference.sample (companion.control.reference)",
    "positioncontroller_update": "PositionController.update (companion.control.position)",
    "finitedifferenceattitudereference_update": "FiniteDifferenceAttitudeReference.update (companion.control.attitude_reference)",
    "geometricpid_update": "GeometricPID.update (companion.control.attitude.geometric_pid)",
    "allocator_allocate": "Allocator.allocate (mixer.allocation)",
    "controlstack_step_total": "ControlStack.step, total (companion.control_stack)",
    "controlstack_step_minus": "ControlStack.step minus the modules it calls: its own bookkeeping",
}


class Replay:
    """A recorded flight and fresh controllers that replay it."""

    def __init__(self, duration: float) -> None:
        from companion.state_estimate import make_state
        from geopid.lab import offline as ol
        from geopid.scenario import load_scenario
        from geopid.so3 import quat_from_matrix

        self.sc = load_scenario("paper-helix", ["plant.actuation=motors"])
        res = ol.run_flight(self.sc, duration=duration)
        self.af = ol.scenario_airframe(self.sc)
        self.ts = [float(t) for t in res.t]
        self.states = [
            make_state(float(res.t[k]), res.position[k], res.velocity[k], quat_from_matrix(res.R[k]), res.omega[k], 0.0)
            for k in range(res.n)
        ]
        self.n = res.n
        self._fresh()

    def _fresh(self) -> None:
        from companion.control_stack import ControlStack
        from companion.outputs import OutputMode
        from geopid.lab import offline as ol

        self.comp = ol.build(self.sc)
        self.stack = ControlStack(self.sc, self.af, OutputMode.MOTORS, H)

    def run_stack(self, n: int) -> None:
        ref, step, ts, states, m = self.comp.reference, self.stack.step, self.ts, self.states, self.n
        for k in range(n):
            j = k % m
            if j == 0:
                self.stack.reset()
            step(states[j], ref.sample(ts[j]))

    def run_composite(self, n: int) -> None:
        c = self.comp
        ref, pc, ar, ctrl, alloc = c.reference, c.position, c.attitude_reference, c.controller, c.allocator
        ts, states, m = self.ts, self.states, self.n
        sat = False
        for k in range(n):
            j = k % m
            if j == 0:
                ar.reset()
                ctrl.reset()
                sat = False
            s = states[j]
            r = ref.sample(ts[j])
            o = pc.update(s.position, s.velocity, s.R, r)
            a = ar.update(o.R_d)
            tau = ctrl.update(s.R, s.omega, a, H, saturated=sat)
            res = alloc.allocate(tau, o.thrust)
            sat = res.saturated

    def breakdown(self, n: int) -> dict[str, float]:
        """Mean microseconds per call of each module over ``n`` composite steps."""
        c = self.comp
        ref, pc, ar, ctrl, alloc = c.reference, c.position, c.attitude_reference, c.controller, c.allocator
        ts, states, m = self.ts, self.states, self.n
        ns = time.perf_counter_ns
        acc = [0, 0, 0, 0, 0]
        stack_ns = 0
        sat = False
        ar.reset()
        ctrl.reset()
        self.stack.reset()
        for k in range(n):
            j = k % m
            if j == 0:
                ar.reset()
                ctrl.reset()
                self.stack.reset()
                sat = False
            s = states[j]
            t0 = ns()
            r = ref.sample(ts[j])
            t1 = ns()
            o = pc.update(s.position, s.velocity, s.R, r)
            t2 = ns()
            a = ar.update(o.R_d)
            t3 = ns()
            tau = ctrl.update(s.R, s.omega, a, H, saturated=sat)
            t4 = ns()
            res = alloc.allocate(tau, o.thrust)
            t5 = ns()
            sat = res.saturated
            self.stack.step(s, r)
            t6 = ns()
            acc[0] += t1 - t0
            acc[1] += t2 - t1
            acc[2] += t3 - t2
            acc[3] += t4 - t3
            acc[4] += t5 - t4
            stack_ns += t6 - t5
        out = {PART_LABELS[key]: a / n / 1e3 for key, a in zip(PART_KEYS, acc)}
        modules = sum(acc[1:]) / n / 1e3
        out[PART_LABELS["controlstack_step_total"]] = stack_ns / n / 1e3
        out[PART_LABELS["controlstack_step_minus"]] = stack_ns / n / 1e3 - modules
        return out


def controller_rows(quick: bool, repeats: int) -> tuple[list[Row], dict[str, Any]]:
    rep = Replay(5.0 if quick else 30.0)
    target_s = 0.05 if quick else 0.25
    n_stack = calibrate(rep.run_stack, target_s)
    n_comp = calibrate(rep.run_composite, target_s)

    rp = None
    n_base = 0
    if rotorpy_side.available():
        log("  recording rotorpy's closed-loop flight ...")
        rp = rotorpy_side.RotorpyLoop(H, 100 if quick else 500)
        n_base = calibrate(rp.controller_updates, target_s)

    base: list[float] = []
    ours: dict[str, list[float]] = {"stack": [], "composite": []}
    for _r in range(repeats):
        if rp is not None:
            base.append(paired_rates(rp.controller_updates, None, n_base, 0, 1).ours[0])
        ours["stack"].append(paired_rates(rep.run_stack, None, n_stack, 0, 1).ours[0])
        ours["composite"].append(paired_rates(rep.run_composite, None, n_comp, 0, 1).ours[0])

    base_label = "rotorpy SE3Control.update"
    rows = []
    notes = {
        "stack": "Reference.sample + ControlStack.step (motors mode): what the companion runs per tick",
        "composite": "the same modules called directly (offline_loop composition), no stack bookkeeping",
    }
    for key in ("stack", "composite"):
        a = ours[key]
        us = [1e6 / x for x in a]
        row = Row(
            f"controller.{key}",
            median(us),
            "us/call",
            baseline=base_label,
            target="ratio >= 5",
            spread=spread(us),
            repeats=len(a),
            section=3,
            note=notes[key],
        )
        if rp is not None:
            b_us = [1e6 / x for x in base]
            ratios = [x / y for x, y in zip(a, base)]  # our calls/s over theirs = their us over ours
            row.baseline_value = median(b_us)
            row.ratio = median(ratios)
            row.extra["ratio_spread"] = spread(ratios)
            row.met = row.ratio >= 5.0
        else:
            row.skipped = True
            row.note += f"; comparison skipped: {ROTORPY_MISSING}"
        rows.append(row)

    bd = rep.breakdown(min(rep.n * 3, 3000 if quick else 9000))
    labels = {v: k for k, v in PART_LABELS.items()}
    for name, us in bd.items():
        rows.append(Row(f"controller.part.{labels[name]}", us, "us/call", section=3, note=name, repeats=1))

    prof: dict[str, Any] = {}
    tool, top = profile_top(lambda: rep.run_stack(n_stack))
    prof["controller.stack"] = {"tool": tool, "top": top}
    if rp is not None:
        tool, top = profile_top(lambda: rp.controller_updates(n_base))
        prof["rotorpy.SE3Control.update"] = {"tool": tool, "top": top}
    prof["controller.breakdown_us"] = bd
    return rows, prof
