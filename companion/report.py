"""The flight summary: one dict, written as JSON (``--report PATH``) and printed as a table.

Keys (stable; tests and scripts read them):

* ARCHITECTURE.md section 8 metrics over the last ``metrics_window`` s of the mission:
  ``att_rms_deg``, ``att_max_deg``, ``omega_rms``, ``pos_rms_m``, ``tau_mean``,
  ``tau_max`` (null in the attitude and rates modes: the torque is computed
  onboard), ``diverged``;
* loop timing: ``loop_hz``, ``jitter_p99_ms``, ``missed_deadlines`` (see
  :class:`companion.loop.LoopStats`; the full record is under ``timing``);
* what was flown: ``mode``, ``scenario``, ``lockstep``, ``rate_hz``, ``duration``,
  ``metrics_window``, ``url``;
* how it ended: ``ok``, ``error``, ``exit_code``, ``refusals``, ``warnings``,
  ``phases`` (phase and clock time at entry), ``mission_start_t`` (vehicle time, s,
  of ``t_m = 0``), ``mission_samples``, ``control_steps`` (every control step of the
  flight, takeoff and landing included);
* ``recording``: where the flight view went and how to open it (null with
  ``--rerun off``), see :func:`companion.session.recording_summary`;
* ``signing``: null without ``--signing-key``, else the vehicle frames by verdict
  (``accepted``, ``unsigned_allowed``, ``rejected``, ``unsigned``, ``bad_signature``,
  ``replayed``; :class:`geopid.mavlink.signing.SigningCounters`);
* ``lost``: null, ``"vehicle"`` (nothing heard from its autopilot for the heartbeat
  timeout) or ``"state"`` (its state stream went stale while it was still heard);
  ``left_offboard``: null, or the mode the vehicle switched to by itself in flight
  (``AUTO.LOITER`` = Hold), which ended the flight;
* ``rejected``: input the link rejected during the flight, by reason (malformed
  packets, signing, state from another component, state stamp jump, ...; empty
  when none), see :meth:`companion.link.MavLink.rejected_counts`;
  ``vehicle_texts_not_shown``: vehicle STATUSTEXTs held back by the print rate limit;
* ``authority_loss``: null, or the loss of control authority that ended the flight
  (``t``, ``action`` land/terminate, ``reason``, ``attitude_error_deg``,
  ``thrust_error_n``, ``saturated_fraction``; :class:`companion.safety.AuthorityLoss`).

Non-finite numbers become ``null`` in the JSON (NaN is not JSON).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, TextIO


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and callable(x.item):  # numpy scalar
        return _clean(x.item())
    return x


def write_json(summary: dict[str, Any], path: str | Path) -> Path:
    """Write ``summary`` as JSON to ``path`` (parents created); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(_clean(summary), indent=2, sort_keys=False) + "\n")
    return p


def _fmt(x: Any, unit: str = "", digits: int = 4) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "n/a"
        return f"{x:.{digits}g}{(' ' + unit) if unit else ''}"
    return f"{x}{(' ' + unit) if unit else ''}"


def format_table(summary: dict[str, Any]) -> str:
    """The summary as an aligned text table."""
    s = summary
    title = f"flight summary: {s.get('scenario')} in {s.get('mode')} mode, {'lockstep' if s.get('lockstep') else 'real time'}"
    rows: list[tuple[str, str]] = [
        ("result", "ok" if s.get("ok") else f"FAILED: {s.get('error') or '?'}"),
        ("mission flown", f"{_fmt(s.get('mission_flown_s'), 's')} of {_fmt(s.get('duration'), 's')}"),
        (f"metrics window (last {_fmt(s.get('metrics_window'))} s)", f"{s.get('mission_samples', 0)} samples"),
        ("attitude error RMS / max", f"{_fmt(s.get('att_rms_deg'), 'deg')} / {_fmt(s.get('att_max_deg'), 'deg')}"),
        ("rate error |omega| RMS", _fmt(s.get("omega_rms"), "rad/s")),
        ("position error RMS", _fmt(s.get("pos_rms_m"), "m")),
        ("torque |tau| mean / max", f"{_fmt(s.get('tau_mean'), 'N m')} / {_fmt(s.get('tau_max'), 'N m')}"),
        ("diverged", _fmt(s.get("diverged"))),
        ("loop rate", _fmt(s.get("loop_hz"), "Hz")),
        (
            "loop jitter p50 / p99 / max",
            f"{_fmt(s.get('timing', {}).get('jitter_p50_ms'), 'ms', 3)} / {_fmt(s.get('jitter_p99_ms'), 'ms', 3)} / "
            f"{_fmt(s.get('timing', {}).get('jitter_max_ms'), 'ms', 3)}",
        ),
        ("missed deadlines", _fmt(s.get("missed_deadlines"))),
        ("step time p99", _fmt(s.get("timing", {}).get("step_p99_ms"), "ms", 3)),
    ]
    if s.get("refusals"):
        rows.append(("vehicle refusals", str(len(s["refusals"]))))
    if s.get("left_offboard"):
        rows.append(("vehicle left offboard for", str(s["left_offboard"])))
    if s.get("lost"):
        rows.append(("lost", "the vehicle" if s["lost"] == "vehicle" else "its state stream (vehicle still heard)"))
    if "rejected" in s:
        rej = s.get("rejected") or {}
        rows.append(
            (
                "rejected input",
                f"{sum(rej.values())}"
                + (" (" + ", ".join(f"{n} {k}" for k, n in sorted(rej.items())) + ")" if rej else ""),
            )
        )
    if s.get("vehicle_texts_not_shown"):
        rows.append(("vehicle messages not shown", f"{s['vehicle_texts_not_shown']} (rate limit)"))
    rec = s.get("recording")
    if "recording" in s and not rec:
        rows.append(("recording", "none (--rerun off)"))
    if rec:
        rows.append(("recording", str(rec.get("id"))))
        for f in rec.get("files") or []:
            rows.append(("  saved to", str(f)))
        if rec.get("viewer_url"):
            rows.append(("  streamed to", str(rec["viewer_url"])))
        if rec.get("grpc_url"):
            rows.append(("  served at", str(rec["grpc_url"])))
        if rec.get("web_url"):
            rows.append(("  web viewer", str(rec["web_url"])))
        if rec.get("dropped"):
            rows.append(("  dropped (queue full)", str(rec["dropped"])))
        if rec.get("open"):
            rows.append(("  open it with", str(rec["open"])))
    width = max(len(k) for k, _ in rows)
    lines = [title, "-" * len(title)]
    lines += [f"  {k.ljust(width)}  {v}" for k, v in rows]
    return "\n".join(lines)


def print_table(summary: dict[str, Any], out: TextIO | None = None) -> None:
    """Print :func:`format_table` (stdout by default), after the queued log lines."""
    import sys

    from companion import console

    console.flush()
    print(format_table(summary), file=out or sys.stdout, flush=True)
