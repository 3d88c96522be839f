"""Disturbance torques ``D`` acting on the rotational dynamics (paper Theorem 2).

    J dOmega/dt = (J Omega) x Omega + tau + D                           (paper (22))

``D`` is in body FRD, N m. The plant accepts:

* ``None``: no disturbance;
* :class:`SinusoidDisturbance`: ARCHITECTURE.md section 8,
  ``D(t) = c + a * sin(omega t + phase)`` elementwise;
* any callable ``(t, state) -> (3,)`` (the single-vehicle plant passes a
  :class:`~sim_bridge.plant.state.VehicleState`; the batch plant passes its
  batch state and accepts ``(3,)`` or ``(N, 3)``).

The plant samples ``D`` at the start of each step, ``D_k = D(t_k, state_k)``,
and holds it over the step with the control torque.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# What the plant accepts as a disturbance.
DisturbanceLike = Union[None, "SinusoidDisturbance", Callable[[float, Any], ArrayLike]]


def _three(value: ArrayLike, name: str) -> tuple[float, float, float]:
    """Three finite floats from a scalar (broadcast) or a length-3 sequence."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"SinusoidDisturbance.{name}: expected a number or 3 numbers, got {value!r}") from None
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"SinusoidDisturbance.{name}: expected a finite number or 3 finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True, init=False)
class SinusoidDisturbance:
    """``D(t) = constant + amplitude * sin(omega * t + phase)``, elementwise (ARCHITECTURE.md section 8).

    Attributes:
        constant: (3,) N m, body FRD.
        amplitude: (3,) N m.
        omega: (3,) angular frequency, rad/s (a scalar is used for all three axes).
        phase: (3,) rad.
    """

    constant: tuple[float, float, float]
    amplitude: tuple[float, float, float]
    omega: tuple[float, float, float]
    phase: tuple[float, float, float]

    def __init__(
        self, constant: ArrayLike = 0.0, amplitude: ArrayLike = 0.0, omega: ArrayLike = 0.0, phase: ArrayLike = 0.0
    ) -> None:
        object.__setattr__(self, "constant", _three(constant, "constant"))
        object.__setattr__(self, "amplitude", _three(amplitude, "amplitude"))
        object.__setattr__(self, "omega", _three(omega, "omega"))
        object.__setattr__(self, "phase", _three(phase, "phase"))

    def value_floats(self, t: float) -> tuple[float, float, float]:
        """``D(t)`` as three floats (the plant's hot path; ``t`` in s)."""
        c, a, w, p = self.constant, self.amplitude, self.omega, self.phase
        sin = math.sin
        return (
            c[0] + a[0] * sin(w[0] * t + p[0]),
            c[1] + a[1] * sin(w[1] * t + p[1]),
            c[2] + a[2] * sin(w[2] * t + p[2]),
        )

    def __call__(self, t: float, state: Any = None) -> Array:
        """``D(t)`` (3,) N m, body FRD; ``state`` is ignored (time-only disturbance)."""
        return np.array(self.value_floats(float(t)))

    @property
    def bound(self) -> float:
        """An upper bound ``gamma >= |D(t)|`` for all t (paper Theorem 2): ``|(|c| + |a|)|``."""
        return math.sqrt(sum((abs(c) + abs(a)) ** 2 for c, a in zip(self.constant, self.amplitude)))

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> SinusoidDisturbance:
        """From a scenario ``[disturbance]`` table with ``kind = "sinusoid"``.

        Keys: ``constant``, ``amplitude``, ``omega``, ``phase`` (each optional, default 0).

        Raises:
            ValueError: another ``kind``, an unknown key, or a bad value.
        """
        kind = table.get("kind", "sinusoid")
        if kind != "sinusoid":
            raise ValueError(f"[disturbance] kind: SinusoidDisturbance needs 'sinusoid', got {kind!r}")
        unknown = set(table) - {"kind", "constant", "amplitude", "omega", "phase"}
        if unknown:
            raise ValueError(f"[disturbance]: unknown key(s) {sorted(unknown)}")
        return cls(
            constant=table.get("constant", 0.0),
            amplitude=table.get("amplitude", 0.0),
            omega=table.get("omega", 0.0),
            phase=table.get("phase", 0.0),
        )


def disturbance_from_table(table: Mapping[str, Any] | None) -> SinusoidDisturbance | None:
    """The plant disturbance for a scenario ``[disturbance]`` table.

    ``None``, an empty table or ``kind = "none"`` give ``None`` (no disturbance);
    ``kind = "sinusoid"`` gives a :class:`SinusoidDisturbance`.

    Raises:
        ValueError: an unknown ``kind`` or a bad value.
    """
    if table is None or len(table) == 0:
        return None
    kind = table.get("kind", "sinusoid")
    if kind == "none":
        extra = set(table) - {"kind"}
        if extra:
            raise ValueError(f"[disturbance] kind = 'none' takes no other keys, got {sorted(extra)}")
        return None
    if kind == "sinusoid":
        return SinusoidDisturbance.from_table(table)
    raise ValueError(f"[disturbance] kind: expected 'none' or 'sinusoid', got {kind!r}")
