"""Steady-state flight metrics of ARCHITECTURE.md section 8, companion side.

Over the last ``window`` seconds of the mission (mission clock, s):

* ``att_rms_deg``, ``att_max_deg``: RMS and max of the attitude error angle,
  the rotation angle of ``Q = R_d^T R`` (deg);
* ``omega_rms``: RMS of ``|omega|``, ``omega = Omega - Q^T Omega_d`` (rad/s);
* ``pos_rms_m``: RMS of ``|b - b_d|`` (m);
* ``tau_mean``, ``tau_max``: mean and max of ``|tau|``, the attitude law's torque
  demand (N m, as the offline loop measures it); None when the torque is not
  known on the companion (attitude and rates modes);
* ``diverged``: a NaN anywhere in the run, or an attitude error above 90 deg
  at the end.

:class:`MetricsCollector` takes one sample per control tick (cheap appends to
a preallocated ring, no allocation in the loop) and :func:`steady_state_metrics`
computes the numbers. Its memory is bounded: it keeps the samples of the last
``window`` seconds (the most a metrics window needs; default
:data:`DEFAULT_RETAIN_S`) and, for the whole flight, whether any sample was
not finite (the ``diverged`` rule); a long flight does not grow it.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

METRIC_KEYS = ("att_rms_deg", "att_max_deg", "omega_rms", "pos_rms_m", "tau_mean", "tau_max", "diverged")


@dataclass(frozen=True)
class Metrics:
    """The ARCHITECTURE.md section 8 metrics (see module docstring); ``n`` samples in the window."""

    att_rms_deg: float
    att_max_deg: float
    omega_rms: float
    pos_rms_m: float
    tau_mean: float | None
    tau_max: float | None
    diverged: bool
    n: int
    window_s: float

    def as_dict(self) -> dict[str, float | bool | None]:
        return {k: getattr(self, k) for k in METRIC_KEYS}


def _rms(x: Array) -> float:
    return float(math.sqrt(float(np.mean(x * x)))) if x.size else math.nan


def _median(x: Array) -> float:
    """``float(np.median(x))`` for a 1-D array without NaN, without importing ``numpy.ma``
    (which ``np.median`` does on its first call: about 1 MB, at the end of a flight)."""
    n = x.size
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    p = np.partition(x, (k - 1, k))
    return float(np.mean(p[k - 1 : k + 1]))


def _window_start(t_end: float, window: float, dt: float) -> float:
    # Half a tick of slack so that a window of exactly k ticks is not cut by rounding.
    return t_end - float(window) + 0.5 * dt


def steady_state_metrics(
    t: ArrayLike,
    att_err_rad: ArrayLike,
    omega_err_norm: ArrayLike,
    pos_err_norm: ArrayLike,
    tau_norm: ArrayLike | None,
    window: float,
    t_end: float | None = None,
) -> Metrics:
    """ARCHITECTURE.md section 8 metrics over the samples with ``t >= t_end - window`` (all arrays (N,)).

    The one definition of these metrics: the SITL flight (this module) and the
    in-process loop (``geopid/lab/offline.py``) both call it, so that their
    numbers compare like for like.

    Args:
        t: mission time of each sample (s), increasing.
        att_err_rad: angle of ``Q`` (rad). omega_err_norm: ``|omega|`` (rad/s).
        pos_err_norm: ``|b - b_d|`` (m). tau_norm: ``|tau|`` (N m), or None if unknown.
        window: length of the steady-state window (s).
        t_end: time of the last planned sample (s); default the last sample's.
            A flight that stopped before ``t_end - window`` has an empty window
            (NaN values, diverged).
    """
    return _metrics(t, att_err_rad, omega_err_norm, pos_err_norm, tau_norm, window, t_end, None)


def _metrics(
    t: ArrayLike,
    att_err_rad: ArrayLike,
    omega_err_norm: ArrayLike,
    pos_err_norm: ArrayLike,
    tau_norm: ArrayLike | None,
    window: float,
    t_end: float | None,
    nonfinite: bool | None,
    dt: float | None = None,
) -> Metrics:
    """:func:`steady_state_metrics`, for a collector that holds only the recent samples: ``nonfinite``
    (when not None) replaces the scan of the arrays for a non-finite value, ``dt`` (when not None)
    the median sample interval (both then of the samples not passed)."""
    ts = np.asarray(t, dtype=float)
    att = np.asarray(att_err_rad, dtype=float)
    om = np.asarray(omega_err_norm, dtype=float)
    pos = np.asarray(pos_err_norm, dtype=float)
    tau = None if tau_norm is None else np.asarray(tau_norm, dtype=float)
    if not window > 0:
        raise ValueError(f"metrics window (s): must be > 0, got {window!r}")
    if ts.size == 0:
        return Metrics(math.nan, math.nan, math.nan, math.nan, None, None, True, 0, float(window))
    if nonfinite is None:
        arrays = [att, om, pos] + ([tau] if tau is not None else [])
        any_nan = any(not np.all(np.isfinite(a)) for a in arrays)
    else:
        any_nan = bool(nonfinite)
    stopped_early = t_end is not None and float(ts[-1]) < float(t_end) - 1e-9
    t_end = float(ts[-1]) if t_end is None else float(t_end)
    if dt is None:
        dt = float(np.median(np.diff(ts))) if ts.size > 1 else 0.0
    sel = ts >= _window_start(t_end, window, dt)
    diverged = bool(any_nan or stopped_early or not math.isfinite(att[-1]) or att[-1] > math.pi / 2.0)
    a = np.degrees(att[sel])
    tau_sel = None if tau is None else tau[sel]
    return Metrics(
        att_rms_deg=_rms(a),
        att_max_deg=float(np.max(a)) if a.size else math.nan,
        omega_rms=_rms(om[sel]),
        pos_rms_m=_rms(pos[sel]),
        tau_mean=None if tau_sel is None else (float(np.mean(tau_sel)) if tau_sel.size else math.nan),
        tau_max=None if tau_sel is None else (float(np.max(tau_sel)) if tau_sel.size else math.nan),
        diverged=diverged,
        n=int(np.count_nonzero(sel)),
        window_s=float(window),
    )


DEFAULT_RETAIN_S = 60.0  # s of samples a collector keeps when not told its window


class MetricsCollector:
    """Per-tick samples of the mission part of a flight, bounded (module docstring).

    A ring of rows ``(t, attitude error, |omega|, |b - b_d|, |tau|)`` that keeps every
    sample of the last ``window`` s (mission time; it doubles only until it spans that
    long, then overwrites the oldest row), plus a whole-flight flag for non-finite
    samples. :meth:`metrics` for a window up to ``window`` equals the metrics of all the
    samples (:func:`steady_state_metrics`): the samples before it are never selected.

    Args:
        with_torque: whether ``tau`` is known (motors mode).
        capacity: initial number of rows.
        window: the longest metrics window (s) it must answer for; default
            :data:`DEFAULT_RETAIN_S`. ``None`` or ``inf`` keeps every sample.

    Attributes:
        n: samples added since the start (not only those kept).
    """

    def __init__(self, with_torque: bool, capacity: int = 16384, window: float | None = DEFAULT_RETAIN_S) -> None:
        self.with_torque = bool(with_torque)
        if window is not None and not window > 0:
            raise ValueError(f"MetricsCollector window (s): must be > 0, got {window!r}")
        self.retain_s = math.inf if window is None else float(window)
        self._buf = np.empty((max(int(capacity), 2), 5))
        self._start = 0  # index of the oldest row kept
        self._kept = 0  # rows kept
        self.n = 0
        self.dropped = 0  # rows overwritten (older than the retained window)
        self._nonfinite = False
        self._t_last = -math.inf
        self._increasing = True  # every t so far above the one before (the window is then a tail)

    def add(
        self, t: float, att_err_rad: float, omega_err_norm: float, pos_err_norm: float, tau_norm: float = math.nan
    ) -> None:
        """One sample at mission time ``t`` (s)."""
        buf = self._buf
        cap = buf.shape[0]
        kept = self._kept
        if kept == cap:
            oldest = float(buf[self._start, 0])
            if t - oldest <= self.retain_s:  # the oldest row may still be in a window: grow
                self._buf = buf = np.concatenate((buf[self._start :], buf[: self._start], np.empty_like(buf)))
                self._start = 0
                cap = buf.shape[0]
                i = kept
                self._kept = kept + 1
            else:  # overwrite the oldest row
                i = self._start
                self._start = i + 1 if i + 1 < cap else 0
                self.dropped += 1
        else:
            i = self._start + kept
            if i >= cap:
                i -= cap
            self._kept = kept + 1
        buf[i] = (t, att_err_rad, omega_err_norm, pos_err_norm, tau_norm)
        if not t > self._t_last:
            self._increasing = False
        self._t_last = t
        isf = math.isfinite
        if not (
            isf(att_err_rad) and isf(omega_err_norm) and isf(pos_err_norm) and (isf(tau_norm) or not self.with_torque)
        ):
            self._nonfinite = True
        self.n += 1

    def _rows(self, first: int = 0, col: int | None = None) -> Array:
        """Kept rows ``first..`` (oldest is 0) in order: a view when they do not wrap, else a copy."""
        buf, s, k = self._buf, self._start, self._kept
        cap = buf.shape[0]
        a = buf if col is None else buf[:, col]
        lo = s + first
        if lo >= cap:
            lo -= cap
        if lo + (k - first) <= cap:
            return a[lo : lo + k - first]
        return np.concatenate((a[lo:], a[: s + k - cap]))

    @property
    def data(self) -> Array:
        """(k, 5) the rows kept, oldest first: t, attitude error (rad), |omega| (rad/s),
        |b - b_d| (m), |tau| (N m). All samples unless older than the retained window."""
        return self._rows()

    def metrics(self, window: float) -> Metrics:
        """ARCHITECTURE.md section 8 metrics over the last ``window`` s (:func:`steady_state_metrics`).

        Only the window's rows are read (and the sample times, for the median interval).
        A ``window`` longer than the collector keeps, after it has dropped samples, covers
        only what is kept: a warning says so, and ``window_s`` is the span kept.
        """
        if self.dropped and window > self.retain_s:
            warnings.warn(
                f"MetricsCollector keeps only the last {self.retain_s:g} s of samples; "
                f"the metrics cover those, not {window:g} s",
                RuntimeWarning,
                stacklevel=2,
            )
            window = self.retain_s
        if not window > 0:
            raise ValueError(f"metrics window (s): must be > 0, got {window!r}")
        first, dt = 0, None
        if self._kept > 1 and self._increasing:
            t = self._rows(col=0)
            d = np.diff(t)
            dt = float(np.median(d)) if np.isnan(d).any() else _median(d)
            # the rows the window selects are a tail: the same selection, fewer rows read
            first = int(np.searchsorted(t, _window_start(float(t[-1]), window, dt), side="left"))
            first = min(first, self._kept - 1)
        d = self._rows(first)
        return _metrics(
            d[:, 0], d[:, 1], d[:, 2], d[:, 3], d[:, 4] if self.with_torque else None, window, None, self._nonfinite, dt
        )
