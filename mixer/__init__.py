"""Airframe geometry, control effectiveness, allocation and the motor thrust curve.

Units and frames (ARCHITECTURE.md section 2): body FRD, SI units. A *wrench* is the
6-vector ``[tau_x, tau_y, tau_z, F_x, F_y, F_z]`` in body FRD (N m, N), the row
order of PX4's control-effectiveness matrix. A motor's *normalized thrust*
``t`` in [0, 1] is its thrust divided by its ``ct``; its *command* ``u`` in
[0, 1] is what goes to the ESC; the thrust curve maps one to the other.
"""

from mixer.airframe import (
    Airframe,
    AirframeError,
    Rotor,
    airframe_from_dict,
    default_airframe,
    default_airframe_path,
    load_airframe,
    resolve_airframe,
    resolve_airframe_path,
)
from mixer.allocation import AIRMODES, AllocationResult, Allocator
from mixer.effectiveness import effectiveness_matrix
from mixer.thrust_curve import command_to_thrust, thrust_to_command

__all__ = [
    "AIRMODES",
    "Airframe",
    "AirframeError",
    "AllocationResult",
    "Allocator",
    "Rotor",
    "airframe_from_dict",
    "command_to_thrust",
    "default_airframe",
    "default_airframe_path",
    "effectiveness_matrix",
    "load_airframe",
    "resolve_airframe",
    "resolve_airframe_path",
    "thrust_to_command",
]
