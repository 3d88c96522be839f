"""The companion computer: flies a PX4-style quadrotor over MAVLink with the geometric PID.

Modules, one job each (frames NED/FRD, SI units; MAVLink units only in ``link``):

* :mod:`companion.urls`: MAVSDK-style connection URLs (parsed; pymavlink device strings for TCP/serial).
* :mod:`companion.link`: the MAVLink 2 connection, a package with one module per job: transport
  (UDP socket, the vehicle's address), signing gate, decode and dispatch (one table by message
  id), STATUSTEXT assembly, sending (heartbeat, commands, set-points).
* :mod:`companion.state_estimate`: the state the controllers see.
* :mod:`companion.control`: the control laws (reference, position loop, attitude laws).
* :mod:`companion.control_stack`: one control step per output mode (pure).
* :mod:`companion.outputs`: output modes, set-point types, thrust normalisation, rate law.
* :mod:`companion.sequencer`: the flight lifecycle state machine and the mission clock.
* :mod:`companion.safety`: stale state, lost heartbeat, never-send-NaN.
* :mod:`companion.metrics`: the ARCHITECTURE.md section 8 steady-state metrics.
* :mod:`companion.flight`: sequencer + control stack + safety + metrics, per tick.
* :mod:`companion.loop`: the real-time fixed-rate loop (timing stats) and the lockstep driver.
* :mod:`companion.session`: connect, set up streams, fly, summarise (``fly``/``demo``).
* :mod:`companion.daemon`: ``companion run`` (UNIX-socket commands, reconnects).
* :mod:`companion.report`: the JSON summary and the printed table.
* :mod:`companion.offboard`: a library class to stream attitude set-points from user code.
* :mod:`companion.cli`: ``companion run|fly|demo|ctl`` (``demo`` starts the bundled vehicle through
  :mod:`geopid.sitl`, the one process launcher, which also holds the pytest fixtures).

``companion`` never imports ``sim_bridge``: the two meet only over MAVLink (docs/ARCHITECTURE.md section 1).
"""
