"""PX4's motor thrust model ``THR_MDL_FAC``: ESC command to normalized rotor thrust.

PX4 models a rotor's thrust as a blend of a linear and a quadratic curve of
its command (``THR_MDL_FAC`` parameter documentation, and
``FunctionMotors::updateValues`` in ``src/lib/mixer_module/functions``):

    t = (1 - fac) u + fac u^2,        u, t in [0, 1], fac in [0, 1]

with ``u`` the command sent to the ESC and ``t`` the rotor thrust divided by
its full thrust ``ct`` (docs/ARCHITECTURE.md section 2). PX4 inverts it with the
root of the quadratic, ``u = -b/(2a) + sqrt(b^2/(4a^2) + t/a)``, ``a = fac``,
``b = 1 - fac``. That form cancels catastrophically for small ``fac`` and
divides by zero at ``fac = 0``; we use the same root rationalised,

    u = 2 t / (b + sqrt(b^2 + 4 a t)),

which is algebraically identical, exact at ``fac = 0`` (``u = t``) and at
``fac = 1`` (``u = sqrt(t)``), and accurate to machine precision in between.

Inputs outside [0, 1] are clipped to [0, 1] first: a rotor cannot produce
negative or more than full thrust, and PX4 clips the allocator's output the
same way before this map.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def _check_fac(fac: float) -> float:
    try:
        f = float(fac)
    except (TypeError, ValueError):
        raise ValueError(f"fac (THR_MDL_FAC): expected a number in [0, 1], got {fac!r}") from None
    if not 0.0 <= f <= 1.0:  # also rejects NaN
        raise ValueError(f"fac (THR_MDL_FAC): must be in [0, 1], got {fac!r}")
    return f


def _clipped_unit(x: ArrayLike, name: str) -> Array:
    """``x`` (any shape) checked finite, then clipped to [0, 1] (module docstring: a rotor's range)."""
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite numbers, got {a.tolist()!r}")
    return np.clip(a, 0.0, 1.0)


def command_to_thrust(u: ArrayLike, fac: float) -> float | Array:
    """Normalized thrust ``t = (1 - fac) u + fac u^2`` of commands ``u``.

    Args:
        u: ESC command(s), any shape; clipped to [0, 1].
        fac: PX4 ``THR_MDL_FAC`` in [0, 1].

    Returns:
        ``t`` in [0, 1], same shape as ``u`` (a float for a scalar ``u``).

    Raises:
        ValueError: ``fac`` outside [0, 1] or a non-finite ``u``.
    """
    f = _check_fac(fac)
    uc = _clipped_unit(u, "u (command)")
    t = uc * ((1.0 - f) + f * uc)
    return float(t) if t.ndim == 0 else t


def thrust_to_command(t: ArrayLike, fac: float) -> float | Array:
    """Command ``u`` in [0, 1] that produces normalized thrust ``t`` (inverse of :func:`command_to_thrust`).

    Args:
        t: normalized rotor thrust(s), any shape; clipped to [0, 1].
        fac: PX4 ``THR_MDL_FAC`` in [0, 1].

    Returns:
        ``u`` in [0, 1], same shape as ``t`` (a float for a scalar ``t``).

    Raises:
        ValueError: ``fac`` outside [0, 1] or a non-finite ``t``.
    """
    f = _check_fac(fac)
    tc = _clipped_unit(t, "t (normalized thrust)")
    b = 1.0 - f
    # Rationalised root of f u^2 + b u - t = 0 (module docstring). The
    # denominator is 0 only for t = 0 and fac = 1, where u = 0: the floor
    # turns 0/0 into 0/tiny = 0.
    den = np.maximum(b + np.sqrt(b * b + 4.0 * f * tc), 1e-300)
    u = np.minimum(2.0 * tc / den, 1.0)  # min: rounding may give 1 + 1 ulp
    return float(u) if u.ndim == 0 else u


def thrust_to_command_scalar(t: float, fac: float) -> float:
    """Scalar, unchecked form of :func:`thrust_to_command` for hot loops.

    ``t`` must already be a finite float and ``fac`` in [0, 1] (the
    allocator validates both once); ``t`` is still clipped to [0, 1].
    """
    if t <= 0.0:
        return 0.0
    if t >= 1.0:
        return 1.0
    b = 1.0 - fac
    u = 2.0 * t / (b + math.sqrt(b * b + 4.0 * fac * t))
    return u if u < 1.0 else 1.0
