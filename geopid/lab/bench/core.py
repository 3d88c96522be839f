"""Rows, statistics, timing and profiling helpers shared by the benchmark sections.

Every figure is one :class:`Row`. A figure measured against a baseline is the
*median of per-repeat ratios*, each repeat timing ours and the baseline side by
side (interleaved), so that the noise of a shared machine (2 cores, other
engineers' jobs) hits both in the same way. ``spread`` is half the range
(max - min) / 2 over the repeats, in the row's unit.
"""

from __future__ import annotations

import cProfile
import gc
import math
import os
import platform
import pstats
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, cast

ROTORPY_MISSING = "rotorpy not installed (pip install .[bench])"

# The keys every row has in --json output (tests check them).
ROW_KEYS = ("name", "value", "unit", "baseline", "baseline_value", "ratio", "target", "met")


@dataclass
class Row:
    """One benchmark figure.

    Attributes:
        name: dotted id, stable across runs (``plant.step.paper`` ...).
        value: our median (None when skipped).
        unit: unit of ``value`` (and of ``baseline_value``).
        baseline: what we compare against (text), or None.
        baseline_value: the baseline's median in ``unit``, or None.
        ratio: median of the per-repeat ratios ours/baseline (or as the note says), or None.
        target: the target as text (``ratio >= 50``, ``value < 1 ms``), or None.
        met: True / False, None when there is no target or the row was skipped.
        spread: half the range over the repeats, in ``unit`` (None for single measurements).
        repeats: number of repeats behind the median.
        skipped: the row could not be measured (``note`` says why).
        note: free text.
        section: the figure number of the brief (1..7).
    """

    name: str
    value: float | None
    unit: str
    baseline: str | None = None
    baseline_value: float | None = None
    ratio: float | None = None
    target: str | None = None
    met: bool | None = None
    spread: float | None = None
    repeats: int | None = None
    skipped: bool = False
    note: str = ""
    section: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The row as JSON-ready data: non-finite floats become None, numpy scalars plain numbers."""
        d = asdict(self)
        return {k: _clean(v) for k, v in d.items()}


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and callable(x.item):
        return _clean(x.item())
    return x


def skipped_row(
    name: str, unit: str, note: str, section: int, baseline: str | None = None, target: str | None = None
) -> Row:
    """A row that could not be measured; present in the output with ``note``."""
    return Row(name, None, unit, baseline=baseline, target=target, met=None, skipped=True, note=note, section=section)


# ---------------------------------------------------------------------- statistics


def median(xs: Sequence[float]) -> float:
    """Median of ``xs`` (at least one sample), as a float."""
    return float(statistics.median(xs))


def spread(xs: Sequence[float]) -> float:
    """Half the range (max - min) / 2; 0 for one sample."""
    return 0.5 * (max(xs) - min(xs)) if xs else math.nan


def percentile(xs: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0..100) of ``xs``, linear between order statistics; nan for no sample."""
    s = sorted(xs)
    if not s:
        return math.nan
    k = (len(s) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


# ---------------------------------------------------------------------- timing


def rate(fn: Callable[[int], Any], n: int) -> float:
    """Calls ``fn(n)`` (which does ``n`` operations) with the garbage collector off; operations per second."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        fn(n)
        dt = time.perf_counter() - t0
    finally:
        if enabled:
            gc.enable()
    return n / dt if dt > 0 else math.inf


def calibrate(fn: Callable[[int], Any], target_s: float, n0: int = 10, n_max: int = 10_000_000) -> int:
    """Number of operations of ``fn`` that take about ``target_s`` seconds."""
    n = n0
    while True:
        t0 = time.perf_counter()
        fn(n)
        dt = time.perf_counter() - t0
        if dt >= 0.05 or n >= n_max:
            break
        n *= 4
    per = dt / n
    return max(1, min(n_max, int(target_s / per))) if per > 0 else n_max


@dataclass
class Paired:
    """Side-by-side measurement of ours and a baseline over ``repeats``."""

    ours: list[float]
    base: list[float]

    @property
    def ratios(self) -> list[float]:
        """Per-repeat ratios ours / baseline (from :func:`paired_rates`, in ops/s: > 1 means ours is faster)."""
        return [a / b for a, b in zip(self.ours, self.base)]


def paired_rates(
    ours: Callable[[int], Any], base: Callable[[int], Any] | None, n_ours: int, n_base: int, repeats: int
) -> Paired:
    """Interleaved rates (ops/s) of ``ours`` and ``base`` (None: no baseline), ``repeats`` times."""
    a: list[float] = []
    b: list[float] = []
    for r in range(repeats):
        # Alternate the order so that neither always runs on a warmer/colder machine.
        if base is not None and r % 2:
            b.append(rate(base, n_base))
            a.append(rate(ours, n_ours))
        else:
            a.append(rate(ours, n_ours))
            if base is not None:
                b.append(rate(base, n_base))
    return Paired(a, b)


# ---------------------------------------------------------------------- profiling


def profile_top(fn: Callable[[], Any], top: int = 8, prefer: str = "auto") -> tuple[str, list[tuple[str, float]]]:
    """Where the time of ``fn()`` goes: ``(tool, [(function, share of total self time), ...])``.

    pyinstrument (statistical, 0.1 ms interval, little distortion) when it is
    installed and ``prefer`` allows, else cProfile (deterministic; it inflates
    the share of small functions).
    """
    if prefer in ("auto", "pyinstrument"):
        try:
            from pyinstrument import Profiler
        except ImportError:
            if prefer == "pyinstrument":
                raise
        else:
            prof = Profiler(interval=0.0001)
            prof.start()
            fn()
            prof.stop()
            root = prof.last_session.root_frame()
            acc: dict[str, float] = {}

            def key_of(f: Any) -> str:
                return f"{f.function} ({_short(f.file_path or '')}:{f.line_no})"

            def walk(f: Any) -> None:
                # pyinstrument puts a frame's own time in synthetic children ("[self]", ...).
                kids = [c for c in f.children if not c.is_synthetic]
                own = f.time - sum(c.time for c in kids)
                if own > 0 and f.function and not f.is_synthetic:
                    k = key_of(f)
                    acc[k] = acc.get(k, 0.0) + own
                for c in kids:
                    walk(c)

            if root is not None:
                walk(root)
            total = sum(acc.values()) or 1.0
            ranked = sorted(acc.items(), key=lambda kv: -kv[1])[:top]
            return "pyinstrument", [(k, v / total) for k, v in ranked]
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    st = cast(_RawStats, pstats.Stats(pr))
    rows = []
    total = 0.0
    for (file, line, func), (_cc, _nc, tt, _ct, _callers) in st.stats.items():
        total += tt
        rows.append((f"{func} ({_short(file)}:{line})", tt))
    rows.sort(key=lambda kv: -kv[1])
    total = total or 1.0
    return "cProfile", [(k, v / total) for k, v in rows[:top]]


class _RawStats(Protocol):
    """``pstats.Stats`` with its raw table, which typeshed's stub does not declare.

    ``stats``: ``{(file, line, function): (primitive calls, calls, self time (s), cumulative time (s), callers)}``
    (CPython ``Lib/pstats.py``). ``get_stats_profile()`` is typed but keys functions by name alone, so two
    functions of one name in different files would merge.
    """

    stats: dict[tuple[str, int, str], tuple[int, int, float, float, dict[Any, Any]]]


def _short(path: str) -> str:
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    if path.startswith(root + os.sep):
        return path[len(root) + 1 :]
    if "site-packages" in path:
        return path.split("site-packages" + os.sep, 1)[1]
    return os.path.basename(path) if path.startswith("/") else path


# ---------------------------------------------------------------------- machine


def machine_info() -> dict[str, Any]:
    """nproc, CPU model, load, Python, numpy (and its BLAS), OPENBLAS_* variables, rotorpy."""
    info: dict[str, Any] = {
        "nproc": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
    }
    try:
        info["loadavg_1m"] = os.getloadavg()[0]
    except OSError:
        pass
    import numpy as np

    info["numpy"] = np.__version__
    info["OPENBLAS_CORETYPE"] = os.environ.get("OPENBLAS_CORETYPE")
    info["OPENBLAS_L2_SIZE"] = os.environ.get("OPENBLAS_L2_SIZE")
    try:
        from threadpoolctl import threadpool_info

        blas = [
            {k: d.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
            for d in threadpool_info()
            if d.get("user_api") == "blas"
        ]
        info["blas"] = blas
    except ImportError:
        info["blas"] = "threadpoolctl not installed"
    from importlib.metadata import PackageNotFoundError, version

    for dist in ("rotorpy", "scipy", "psutil", "pyinstrument", "rerun-sdk", "pymavlink"):
        try:
            info[dist] = version(dist)
        except PackageNotFoundError:
            info[dist] = None
    return info


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


# ---------------------------------------------------------------------- output


def fmt_num(x: float | None, digits: int = 3) -> str:
    """``x`` for a table: ``-`` for None or non-finite, ``yes``/``no`` for a bool, else ``digits`` significant digits."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    ax = abs(x)
    if ax != 0 and (ax >= 1e6 or ax < 1e-3):
        return f"{x:.{digits}g}"
    if ax >= 100:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def format_rows(rows: Sequence[Row]) -> str:
    """An aligned text table of ``rows``."""
    head = ("figure", "value", "+-", "unit", "baseline", "ratio", "target", "met")
    body = []
    for r in rows:
        met = "skip" if r.skipped else ("-" if r.met is None else ("yes" if r.met else "NO"))
        body.append(
            (
                r.name,
                fmt_num(r.value),
                fmt_num(r.spread, 2) if r.spread is not None else "",
                r.unit,
                fmt_num(r.baseline_value),
                fmt_num(r.ratio),
                r.target or "",
                met,
            )
        )
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)


def markdown_rows(rows: Sequence[Row]) -> str:
    """``rows`` as a Markdown table (docs/benchmarks.md)."""
    out = [
        "| figure | value | ± | unit | baseline | baseline value | ratio | target | met | note |",
        "|---|---:|---:|---|---|---:|---:|---|---|---|",
    ]
    for r in rows:
        met = "skipped" if r.skipped else ("" if r.met is None else ("**yes**" if r.met else "**no**"))
        out.append(
            "| "
            + " | ".join(
                (
                    f"`{r.name}`",
                    fmt_num(r.value),
                    fmt_num(r.spread, 2) if r.spread is not None else "",
                    r.unit,
                    r.baseline or "",
                    fmt_num(r.baseline_value),
                    fmt_num(r.ratio),
                    r.target or "",
                    met,
                    r.note.replace("|", "/"),
                )
            )
            + " |"
        )
    return "\n".join(out)


def log(msg: str) -> None:
    """Print a progress line at once (the bench runs for minutes)."""
    print(msg, flush=True)
