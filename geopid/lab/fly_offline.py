"""Fly one scenario in-process (plant + companion control laws, no MAVLink) and print its metrics.

Examples::

    scripts/fly_offline.py paper-helix
    scripts/fly_offline.py paper-helix --set control.attitude=geometric_pd --json
    scripts/fly_offline.py my_scenario.toml --set control.attitude_gains.k_I=0.0 --set plant.actuation=motors
    scripts/fly_offline.py --list

Exit status: 0 flown (also when the flight diverged: see ``diverged``), 2 a bad
scenario, override or option (a one-line message, no traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

from geopid.scenario import ScenarioError, list_scenarios, load_scenario


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fly_offline.py",
        description="Fly a scenario in-process and print the ARCHITECTURE.md section 8 metrics (last metrics_window s).",
    )
    p.add_argument(
        "scenario",
        nargs="?",
        default="paper-helix",
        help="bundled scenario name (see --list) or path to a TOML file (default: paper-helix)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a scenario value (TOML syntax; repeatable), e.g. control.attitude_gains.k_I=0.0",
    )
    p.add_argument("--controller", metavar="NAME", help="shorthand for --set control.attitude=NAME")
    p.add_argument("--seed", type=int, help="random seed (noise, random initial offsets); default: the scenario's")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument("--save", metavar="FILE.npz", help="also save the time series to a .npz file")
    p.add_argument("--list", action="store_true", help="list the bundled scenarios and exit")
    return p


def _clean(v: Any) -> Any:
    """JSON-safe value: NaN/inf -> null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.list:
        print("\n".join(list_scenarios()))
        return 0
    overrides = list(args.overrides)
    if args.controller:
        overrides.append(f"control.attitude={args.controller}")
    try:
        sc = load_scenario(args.scenario, overrides)
        if args.seed is not None and args.seed < 0:
            raise ScenarioError(f"--seed: expected an integer >= 0, got {args.seed}")
        from geopid.lab.offline import compute_metrics, run_flight

        res = run_flight(sc, seed=args.seed)
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    metrics = compute_metrics(res, sc.metrics_window)
    if args.save:
        import numpy as np

        arrays: dict[str, Any] = {k: v for k, v in vars(res).items() if isinstance(v, np.ndarray)}
        try:
            np.savez_compressed(args.save, **arrays)
        except OSError as exc:
            print(f"error: cannot write {args.save}: {exc.strerror}", file=sys.stderr)
            return 2
    if args.json:
        out = {
            "scenario": sc.name,
            "controller": res.controller,
            "actuation": res.actuation,
            "overrides": list(sc.overrides),
            "seed": sc.seed if args.seed is None else args.seed,
            "window_s": sc.metrics_window,
            "flown_s": res.n * res.physics_dt,
            "wall_time_s": res.wall_time,
            "reason": res.reason,
            **{k: _clean(v) for k, v in metrics.items()},
        }
        print(json.dumps(out))
        return 0
    print(
        f"{sc.name}: {res.controller}, actuation {res.actuation}, {res.n * res.physics_dt:.2f} s flown "
        f"in {res.wall_time:.2f} s wall" + (f" ({res.reason})" if res.reason else "")
    )
    units = {
        "att_rms_deg": "deg",
        "att_max_deg": "deg",
        "omega_rms": "rad/s",
        "pos_rms_m": "m",
        "tau_mean": "N m",
        "tau_max": "N m",
    }
    print(f"metrics over the last {sc.metrics_window:g} s:")
    for k, v in metrics.items():
        print(f"  {k:12s} {v:.6g} {units[k]}" if k in units else f"  {k:12s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
