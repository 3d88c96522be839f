"""Attitude laws behind one interface (:class:`AttitudeController`).

* :class:`GeometricPID`: the paper's geometric PID (variant ``"corrected"``, the
  default, or ``"paper"``, eq. (10)-(11) as published); ``k_I = 0`` is the
  geometric PD.
* :class:`EulerPID`: the classic ZYX Euler-angle PID baseline, with
  (``"euler_pid"``) or without (``"euler_pid_unwrapped"``) wrapping of the yaw error.
* :class:`Px4CascadeAttitude`: adapter over ``geopid.px4.cascade.Px4Cascade``
  (PX4's quaternion attitude P and body-rate PID).
* :mod:`~companion.control.attitude.lyapunov`: the paper's ``V`` and ``dV/dt``,
  the term its proof drops, the disturbance term.

:mod:`~companion.control.attitude.registry` registers each law once (name, class,
gains section, fast path); ``make_attitude_controller(control_cfg, airframe)`` builds
the one a scenario asks for. :class:`BatchGeometricPID`
(:mod:`~companion.control.attitude.geometric_pid_batch`) is the geometric PID
vectorised over N vehicles, for the study's sweeps.
Frames: ``R`` body FRD to world NED, rates rad/s in body FRD, torque N m in body FRD.
"""

from companion.control.attitude.base import AttitudeController, AttitudeDiagnostics, FloatAttitudeLaw
from companion.control.attitude.euler_pid import EulerPID
from companion.control.attitude.geometric_pid import GeometricPID, validate_attitude_gains
from companion.control.attitude.geometric_pid_batch import BatchGeometricPID
from companion.control.attitude.px4_cascade import Px4CascadeAttitude
from companion.control.attitude.registry import (
    CONTROLLER_NAMES,
    LAWS,
    AttitudeLaw,
    attitude_law,
    check_control,
    make_attitude_controller,
)
from companion.control.attitude_reference import AttitudeReference

__all__ = [
    "CONTROLLER_NAMES",
    "LAWS",
    "AttitudeController",
    "AttitudeDiagnostics",
    "AttitudeLaw",
    "AttitudeReference",
    "BatchGeometricPID",
    "EulerPID",
    "FloatAttitudeLaw",
    "GeometricPID",
    "Px4CascadeAttitude",
    "attitude_law",
    "check_control",
    "make_attitude_controller",
    "validate_attitude_gains",
]
