"""The vehicle and the companion as processes: one launcher, one instance allocator, the pytest fixtures.

* :mod:`geopid.sitl.ports`: the PX4 SITL port plan of an instance, whether a
  port is free, and who holds a busy one (``/proc``).
* :mod:`geopid.sitl.instances`: leases of instances whose ports (including the
  ones instances 40 apart share) no other lease holds, across processes and
  pytest-xdist workers (lock files).
* :mod:`geopid.sitl.processes`: :class:`~geopid.sitl.processes.ChildProcess`,
  :class:`~geopid.sitl.processes.VehicleProcess`,
  :class:`~geopid.sitl.processes.CompanionProcess` (start, wait until ready,
  stop by signal then SIGKILL, exit status and output kept).
* :mod:`geopid.sitl.pytest_plugin`: the ``geopid_sitl`` pytest plugin
  (``sitl_instance``, ``sitl_vehicle``, ``sitl_companion``).

It starts ``sim-bridge`` and ``companion`` as programs and imports neither
package (docs/ARCHITECTURE.md section 1).
"""

from geopid.sitl.instances import InstanceLease, allocate, find_free_instance, reserve, try_lease
from geopid.sitl.ports import MAX_INSTANCE, describe_busy, instance_free, instance_ports, port_free, port_holders
from geopid.sitl.processes import (
    ChildProcess,
    CompanionProcess,
    VehicleProcess,
    VehicleStartError,
    companion_command,
    kill_process_group,
    sim_bridge_command,
    stop_process_group,
)

__all__ = [
    "MAX_INSTANCE",
    "ChildProcess",
    "CompanionProcess",
    "InstanceLease",
    "VehicleProcess",
    "VehicleStartError",
    "allocate",
    "companion_command",
    "describe_busy",
    "find_free_instance",
    "instance_free",
    "instance_ports",
    "kill_process_group",
    "port_free",
    "port_holders",
    "reserve",
    "sim_bridge_command",
    "stop_process_group",
    "try_lease",
]
