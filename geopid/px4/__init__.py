"""PX4-style onboard multicopter control laws (PX4's structure and default gains, our code).

Used by the simulated vehicle (``sim_bridge``) to fly attitude, rate and position
set-points the way PX4 does, and by the paper study as the "PX4 cascade" baseline.

* :class:`AttitudeControl`: quaternion P with reduced attitude and yaw weight
  (PX4 ``mc_att_control/AttitudeControl``), attitude to body-rate set-point.
* :class:`RateControl`: body-rate PID with allocator-feedback anti-windup
  (PX4 ``src/lib/rate_control``), rate to normalized torque.
* :class:`PositionControl`: position P, velocity PID, acceleration to thrust vector
  and attitude (PX4 ``mc_pos_control/PositionControl`` and ``ControlMath``).
* :class:`Px4Cascade`: attitude P -> rate PID -> torque in N m for an airframe, with
  the companion's attitude-controller interface ``update(R, omega, ref, dt, saturated)``.
* :mod:`geopid.px4.thrust_mapping`: PX4 normalized thrust/torque <-> N, N m.

Conventions (ARCHITECTURE.md section 2): world NED, body FRD, quaternions ``(w, x, y, z)``
body to world, SI units except PX4's normalized thrust and torque.
"""

from geopid.px4.attitude_control import AttitudeControl, AttitudeGains
from geopid.px4.cascade import Px4Cascade
from geopid.px4.position_control import (
    PositionControl,
    PositionControlOutput,
    PositionControlParams,
    body_z_to_attitude,
    thrust_to_attitude,
)
from geopid.px4.rate_control import RateControl, RateGains
from geopid.px4.thrust_mapping import (
    hover_thrust,
    newton_metres_to_torque,
    newtons_to_thrust,
    thrust_to_newtons,
    torque_scale,
    torque_to_newton_metres,
)

__all__ = [
    "AttitudeControl",
    "AttitudeGains",
    "PositionControl",
    "PositionControlOutput",
    "PositionControlParams",
    "Px4Cascade",
    "RateControl",
    "RateGains",
    "body_z_to_attitude",
    "hover_thrust",
    "newton_metres_to_torque",
    "newtons_to_thrust",
    "thrust_to_attitude",
    "thrust_to_newtons",
    "torque_scale",
    "torque_to_newton_metres",
]
