"""The companion computer: flies a PX4-style quadrotor over MAVLink with the geometric PID.

Modules, one job each (frames NED/FRD, SI units; MAVLink units only in ``link``):

* :mod:`companion.urls`: MAVSDK-style connection URLs -> pymavlink device strings.
* :mod:`companion.link`: the MAVLink 2 connection (heartbeats, stream requests, the
  freshest state, COMMAND_ACK/STATUSTEXT events, set-point messages).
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
* :mod:`companion.sitl`, :mod:`companion.pytest_plugin`: the bundled vehicle as a child
  process, and pytest fixtures for SITL flight tests.
* :mod:`companion.cli`: ``companion run|fly|demo|ctl``.

``companion`` never imports ``sim_bridge``: the two meet only over MAVLink (docs/CONTRACTS.md).
"""
