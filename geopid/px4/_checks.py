"""Input checks shared by the PX4 controller ports (attitude, rate and cascade)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


def finite_vector(x: ArrayLike, name: str, n: int = 3) -> NDArray[np.float64]:
    """``x`` as a finite float array of shape ``(n,)`` (no copy when it already is one).

    Raises:
        ValueError: wrong shape, or a NaN / inf entry (the message names ``name``).
    """
    v = np.asarray(x, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {v.shape}")
    # A NaN or inf anywhere makes the sum non-finite; cheaper than np.all(np.isfinite(v)).
    if not math.isfinite(float(v.sum())):
        raise ValueError(f"{name}: must be finite, got {v.tolist()}")
    return v


def time_step(dt: float) -> float:
    """``dt`` (s) as a float, checked finite and > 0 (every controller update integrates over it).

    Raises:
        ValueError: ``dt`` NaN, infinite or <= 0.
    """
    h = float(dt)
    if not math.isfinite(h) or h <= 0.0:
        raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")
    return h
