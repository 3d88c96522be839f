"""The simulated vehicle's physics: rigid body, rotors, disturbance, ground.

World NED, body FRD, ``R`` body to world, SI units (ARCHITECTURE.md section 2).

* :class:`VehicleState` -- immutable state value (``state.py``).
* :class:`Quadrotor` -- one vehicle; ``step`` (rotor commands through thrust
  curve and motor lag) and ``step_wrench`` (thrust and torque applied
  directly), pure functions of ``(state, input, h)`` (``quadrotor.py``).
* Rotation integrators ``"paper"`` (explicit, paper section 5.1) and
  ``"lgvi"`` (implicit, Lee-Leok-McClamroch) (``rotation.py``).
* :class:`SinusoidDisturbance`, :func:`disturbance_from_table` (``disturbance.py``).
* :class:`~sim_bridge.plant.batch.BatchQuadrotor` -- N vehicles vectorised
  (``batch.py``; import it from there).
"""

from sim_bridge.plant.disturbance import SinusoidDisturbance, disturbance_from_table
from sim_bridge.plant.quadrotor import Quadrotor
from sim_bridge.plant.rotation import (
    INTEGRATORS,
    LieGroupVariational,
    PaperExplicit,
    RotationIntegrator,
    make_rotation_integrator,
)
from sim_bridge.plant.state import VehicleState

__all__ = [
    "INTEGRATORS",
    "LieGroupVariational",
    "PaperExplicit",
    "Quadrotor",
    "RotationIntegrator",
    "SinusoidDisturbance",
    "VehicleState",
    "disturbance_from_table",
    "make_rotation_integrator",
]
