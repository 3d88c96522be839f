"""The companion's control laws: pure classes, no MAVLink, no sockets (ARCHITECTURE.md section 1).

* :mod:`companion.control.reference`: desired trajectories with analytic derivatives.
* :mod:`companion.control.position`: the paper's position loop (Sasi2018 eq. 18), thrust
  and desired attitude ``R_d``.
* :mod:`companion.control.attitude_reference`: ``AttitudeReference`` (``R_d``,
  ``Omega_d``, ``dOmega_d``) by the paper's finite difference on SO(3) or analytically.
* :mod:`companion.control.attitude`: the attitude laws (geometric PID of the paper, baselines).

Frames: world NED, body FRD, ``R`` body to world; SI units.
"""
