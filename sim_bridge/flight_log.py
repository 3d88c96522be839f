"""``--ulog DIR``: PX4-style ULog flight logs of the vehicle, one file per flight, arming to disarming.

PX4's logger with its default ``SDLOG_MODE`` 0 logs "from arming until disarm"
(``src/modules/logger/logger.cpp``: ``Logger::run`` starts a log on the armed edge of
``actuator_armed`` and stops it on the disarmed one); so does this: the vehicle's arming hook
(:attr:`sim_bridge.vehicle.Vehicle.on_arming`) opens ``DIR/YYYY-MM-DD/HH_MM_SS.ulg``
(:mod:`geopid.ulog.names`, PX4's names) with :func:`geopid.ulog.open_log`, disarming closes it
(after the disarming STATUSTEXT, at the end of that loop iteration: :meth:`FlightLog.poll`), and
so do SIGINT/SIGTERM and the end of the run (:meth:`FlightLog.close`, from the server's close).

Contents, in PX4's order (``Logger::start_log_file``): information messages (``sys_name``,
``ver_sw``: ``git describe`` of the checkout or the package version, ``ver_hw`` ``SITL``,
``sys_uuid``: the AUTOPILOT_VERSION uid in hex, ``time_ref_utc`` 0: the file name is UTC), the
formats, every parameter of the table with its value at arming; then the data, every
parameter set during the flight ('P' in the data section, as PX4 logs ``parameter_update``),
and every STATUSTEXT the vehicle sends as a logged message ('L') with its MAVLink severity
as the level (PX4's ``mavlink_log`` levels are the same numbers).

Topics (:mod:`geopid.ulog.topics`, PX4 v1.15 fields) are filled from what the vehicle
computes: the plant state (ground truth: this vehicle has no estimator), the position set-point
it flies (:meth:`~sim_bridge.vehicle.Vehicle.control_setpoint`), and from the onboard
controller's last step (:attr:`~sim_bridge.sim.Simulation.actuation`) its rotor commands,
collective thrust and its loops' set-points: the attitude set-point (the position loop's output,
or the companion's in offboard attitude), the rate set-point (the attitude loop's output, or the
companion's rates) and the normalized torque before allocation, as PX4 publishes them
(``src/modules/mc_pos_control/MulticopterPositionControl.cpp``,
``src/modules/mc_att_control/mc_att_control_main.cpp``,
``src/modules/mc_rate_control/MulticopterRateControl.cpp``). What it does not model is left at
PX4's "unknown": NaN for floats where PX4 uses NaN (a set-point axis not controlled, a loop that
did not run: direct motor set-points, ``alt_ellipsoid`` without a geoid), 0 or false otherwise.

Rates: PX4's logger default profile (``src/modules/logger/logged_topics.cpp``,
``LoggedTopics::add_default_topics``; the interval in ms is its ``add_topic`` argument):
``vehicle_angular_velocity`` 20, ``vehicle_rates_setpoint`` 20, ``vehicle_thrust_setpoint`` 20,
``vehicle_torque_setpoint`` 20, ``vehicle_attitude`` 50, ``vehicle_attitude_setpoint`` 50,
``vehicle_local_position`` 100, ``vehicle_local_position_setpoint`` 100, ``actuator_motors``
100, ``actuator_outputs`` 100, ``trajectory_setpoint`` 200, ``vehicle_global_position`` 200,
``battery_status`` 200; ``vehicle_status`` and ``vehicle_land_detected`` (interval 0: every
publication) on change and at the rate their publishers keep (commander 2 Hz, land detector
1 Hz). Our own ``sim_ground_truth`` and ``sim_disturbance`` at 20 ms, the interval of PX4
SITL's ``vehicle_local_position_groundtruth``. The SITL build's full-rate extras are not
followed: per-tick cost matters more here (lockstep speed).

Cost: :meth:`FlightLog.step` runs after every physics step; disarmed it is one attribute
test, armed one comparison until the next topic is due (every 20 ms of simulated time); a
due sample is built from floats and packed into the threaded writer's queue
(:class:`geopid.ulog.ThreadedULogWriter`: the disk is its thread's business). A full disk or
a vanished directory stops the logging with a warning on stderr and a STATUSTEXT; the flight
goes on.

Units and frames as PX4's: world NED (m, m/s, m/s^2), body FRD (rad/s), quaternions
``(w, x, y, z)`` body FRD -> world NED, timestamps in microseconds of simulated time (the
``t_us`` of ``--log``, so the two logs line up sample for sample).
"""

from __future__ import annotations

import logging
import math
import subprocess
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Final

import numpy as np

from geopid.so3 import quat_from_matrix
from geopid.ulog import ThreadedULogWriter, ULogError, open_log
from geopid.ulog import topics as T
from geopid.ulog.format import Topic
from sim_bridge.geo import GeoReference
from sim_bridge.modes import Mode, Severity
from sim_bridge.plant.disturbance import SinusoidDisturbance
from sim_bridge.setpoints import PositionSetpoint, Setpoint
from sim_bridge.sim import Simulation
from sim_bridge.telemetry import BATTERY_CELL_MV, BATTERY_CELLS

log = logging.getLogger(__name__)

SYS_NAME: Final = "geopid-px4 sim_bridge"
VER_HW: Final = "SITL"
PACKAGE: Final = "geopid-px4"
TOPICS: Final[tuple[Topic, ...]] = (
    T.VEHICLE_ATTITUDE,
    T.VEHICLE_ATTITUDE_SETPOINT,
    T.VEHICLE_RATES_SETPOINT,
    T.VEHICLE_ANGULAR_VELOCITY,
    T.VEHICLE_LOCAL_POSITION,
    T.VEHICLE_LOCAL_POSITION_SETPOINT,
    T.TRAJECTORY_SETPOINT,
    T.VEHICLE_GLOBAL_POSITION,
    T.ACTUATOR_MOTORS,
    T.ACTUATOR_OUTPUTS,
    T.VEHICLE_THRUST_SETPOINT,
    T.VEHICLE_TORQUE_SETPOINT,
    T.VEHICLE_STATUS,
    T.VEHICLE_LAND_DETECTED,
    T.BATTERY_STATUS,
    T.SIM_GROUND_TRUTH,
    T.SIM_DISTURBANCE,
)

# Intervals in us of simulated time (module docstring: logged_topics.cpp add_default_topics).
FAST_US: Final = 20_000  # angular velocity, rates/thrust/torque set-points, ground truth, disturbance
ATTITUDE_US: Final = 50_000  # vehicle_attitude, vehicle_attitude_setpoint
POSITION_US: Final = 100_000  # local position and its set-point, actuator_motors, actuator_outputs
SLOW_US: Final = 200_000  # trajectory_setpoint, vehicle_global_position, battery_status
STATUS_US: Final = 500_000  # vehicle_status: Commander publishes at least at 2 Hz
LAND_US: Final = 1_000_000  # vehicle_land_detected: LandDetector publishes at least at 1 Hz

# PX4 v1.15 msg/VehicleStatus.msg NAVIGATION_STATE_* of our modes.
NAV_STATE: Final[dict[Mode, int]] = {
    Mode.MANUAL: 0,
    Mode.ALTCTL: 1,
    Mode.POSCTL: 2,
    Mode.MISSION: 3,
    Mode.HOLD: 4,  # AUTO_LOITER
    Mode.RTL: 5,
    Mode.ACRO: 10,
    Mode.OFFBOARD: 14,
    Mode.STABILIZED: 15,
    Mode.TAKEOFF: 17,
    Mode.LAND: 18,
    Mode.FOLLOW: 19,
    Mode.PRECLAND: 20,
}
# The modes a user can select on this vehicle (vehicle.py: no RC, some AUTO modes not implemented).
_SELECTABLE = (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.OFFBOARD)
VALID_NAV_STATES_MASK: Final = sum(1 << s for s in NAV_STATE.values())
CAN_SET_NAV_STATES_MASK: Final = sum(1 << NAV_STATE[m] for m in _SELECTABLE)
ARMING_STATE_DISARMED: Final = 1
ARMING_STATE_ARMED: Final = 2
# VehicleStatus.msg ARM_DISARM_REASON_*, by the reason words of vehicle.py's STATUSTEXTs.
ARM_DISARM_REASON: Final[dict[str, int]] = {
    "external command": 4,  # COMMAND_EXTERNAL
    "forced external command": 4,
    "landing": 7,  # AUTO_DISARM_LAND
    "auto preflight disarming": 8,  # AUTO_DISARM_PREFLIGHT
    "flight termination": 9,  # KILL_SWITCH (PX4's termination is a kill)
    "simulation failure": 11,  # FAILURE_DETECTOR
}
VEHICLE_TYPE_ROTARY_WING: Final = 1
MAV_TYPE_QUADROTOR: Final = 2
# PX4 SITL's pwm_out_sim maps [0, 1] onto PWM_MAIN_MIN..PWM_MAIN_MAX (1000..2000 us by default).
PWM_MIN_US: Final = 1000.0
PWM_RANGE_US: Final = 1000.0

NAN = math.nan
_NAN3 = (NAN, NAN, NAN)
_NAN4 = (NAN, NAN, NAN, NAN)


def software_version() -> str:
    """``git describe --always --dirty --tags`` of the checkout this module runs from, else the
    installed package version (PX4's ``ver_sw`` is its git hash). An installed copy inside some
    other repository (a virtual environment in a project) is not a checkout: the package version."""
    here = Path(__file__).resolve()

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", *args], cwd=here.parent, capture_output=True, text=True, timeout=5.0, check=False
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None

    top = git("rev-parse", "--show-toplevel")
    if top is not None and Path(top).resolve() / here.parent.name / here.name == here:
        described = git("describe", "--always", "--dirty", "--tags")
        if described is not None:
            return described
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(PACKAGE)
    except PackageNotFoundError:
        return "unknown"


def check_log_directory(directory: str | Path) -> Path:
    """``directory`` made if missing and proven writable (a file created and removed in it).

    Raises ValueError with a one-line reason: a path that is not a directory, or one where
    no file can be created."""
    import tempfile

    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ValueError(f"{d} is not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=d, prefix=".sim-bridge-probe-"):
            pass
    except OSError as e:
        raise ValueError(f"cannot write log files in {d}: {e.strerror or e}") from None
    return d


# Samples: one composer per topic (geopid.ulog.format.Topic.composer), the values in the order named.
_ATT = T.VEHICLE_ATTITUDE.composer("timestamp_sample", "q")
_ATT_SP = T.VEHICLE_ATTITUDE_SETPOINT.composer(
    "roll_body", "pitch_body", "yaw_body", "yaw_sp_move_rate", "q_d", "thrust_body"
)
_RATES_SP = T.VEHICLE_RATES_SETPOINT.composer("roll", "pitch", "yaw", "thrust_body")
_ANG_VEL = T.VEHICLE_ANGULAR_VELOCITY.composer("timestamp_sample", "xyz", "xyz_derivative")
_LPOS_NAMES = (
    "timestamp_sample",
    "xy_valid",
    "z_valid",
    "v_xy_valid",
    "v_z_valid",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "z_deriv",
    "ax",
    "ay",
    "az",
    "heading",
    "unaided_heading",
    "heading_good_for_control",
    "xy_global",
    "z_global",
    "ref_timestamp",
    "ref_lat",
    "ref_lon",
    "ref_alt",
    "dist_bottom",
    "dist_bottom_valid",
)
_LPOS = T.VEHICLE_LOCAL_POSITION.composer(*_LPOS_NAMES)
_LPOS_SP = T.VEHICLE_LOCAL_POSITION_SETPOINT.composer(
    "x", "y", "z", "vx", "vy", "vz", "acceleration", "thrust", "yaw", "yawspeed"
)
_TRAJ_SP = T.TRAJECTORY_SETPOINT.composer("position", "velocity", "acceleration", "jerk", "yaw", "yawspeed")
_GPOS = T.VEHICLE_GLOBAL_POSITION.composer("timestamp_sample", "lat", "lon", "alt", "alt_ellipsoid", "terrain_alt")
_MOTORS = T.ACTUATOR_MOTORS.composer("timestamp_sample", "control")
_OUTPUTS = T.ACTUATOR_OUTPUTS.composer("noutputs", "output")
_THRUST_SP = T.VEHICLE_THRUST_SETPOINT.composer("timestamp_sample", "xyz")
_TORQUE_SP = T.VEHICLE_TORQUE_SETPOINT.composer("timestamp_sample", "xyz")
_STATUS = T.VEHICLE_STATUS.composer(
    "armed_time",
    "takeoff_time",
    "arming_state",
    "latest_arming_reason",
    "latest_disarming_reason",
    "nav_state_timestamp",
    "nav_state_user_intention",
    "nav_state",
    "valid_nav_states_mask",
    "can_set_nav_states_mask",
    "vehicle_type",
    "failsafe",
    "system_type",
    "system_id",
    "component_id",
    "safety_off",
    "power_input_valid",
    "pre_flight_checks_pass",
)
_LAND = T.VEHICLE_LAND_DETECTED.composer(
    "ground_contact", "maybe_landed", "landed", "in_descend", "close_to_ground_or_skipped_check", "at_rest"
)
_TRUTH = T.SIM_GROUND_TRUTH.composer(
    "position", "velocity", "q", "omega", "rotor_thrust", "rotor_command", "n_rotors", "orth_err"
)
_DIST = T.SIM_DISTURBANCE.composer("torque", "force")


def _battery_sample() -> tuple[Any, ...]:
    """The battery as telemetry.py reports it (BATTERY_STATUS, SYS_STATUS): a full 4S pack, current and
    consumption unknown (-1, as BATTERY_STATUS sends them), time remaining and temperature NaN."""
    cell_v = BATTERY_CELL_MV / 1000.0
    volts = BATTERY_CELLS * cell_v
    cells = (cell_v,) * BATTERY_CELLS + (0.0,) * (14 - BATTERY_CELLS)
    compose = T.BATTERY_STATUS.composer(
        "connected",
        "voltage_v",
        "voltage_filtered_v",
        "current_a",
        "current_filtered_a",
        "current_average_a",
        "discharged_mah",
        "remaining",
        "scale",
        "time_remaining_s",
        "temperature",
        "cell_count",
        "id",
        "voltage_cell_v",
    )
    return compose((True, volts, volts, -1.0, -1.0, -1.0, -1.0, 1.0, 1.0, NAN, NAN, BATTERY_CELLS, 1, *cells))


class FlightLog:
    """ULog recording of one vehicle, one file per flight (module docstring).

    Args:
        directory: where the logs go (checked by :func:`check_log_directory` first).
        sim: the simulation; its vehicle's arming hook and its parameter table's listener are
            taken here (one flight log per simulation).
        home: origin of the local frame (``ref_lat``/``ref_lon``/``ref_alt``, global position).
        sysid, compid: the vehicle's MAVLink ids (``vehicle_status``, ``sys_uuid``).
    """

    def __init__(self, directory: str | Path, sim: Simulation, home: GeoReference, sysid: int, compid: int = 1) -> None:
        self.directory = Path(directory)
        self.sim = sim
        self.home = home
        self.sysid = sysid
        self.compid = compid
        self.info: dict[str, str | int | float] = {
            "sys_name": SYS_NAME,
            "ver_sw": software_version(),
            "ver_hw": VER_HW,
            "sys_uuid": f"{0x5349_4D42_0000_0000 | sysid:016x}",  # telemetry.py AUTOPILOT_VERSION uid
            "time_ref_utc": 0,
        }
        #: paths of the logs of this run, the open one last
        self.paths: list[Path] = []
        self._w: ThreadedULogWriter | None = None
        self._closing = False  # disarmed: closed at the next poll()
        self._failure_reported = False
        self._next = 0  # us: the next time any topic is due
        self._due: list[int] = []
        self._armed_at = 0
        self._takeoff_at = 0
        self._disarm_reason = 0
        self._nav_at = 0
        self._last_mode = sim.vehicle.mode
        self._last_landed = sim.vehicle.landed
        self._last_status: tuple[Any, ...] = ()
        self._prev_omega: Sequence[float] = (0.0, 0.0, 0.0)
        self._battery = _battery_sample()
        n = sim.airframe.n_rotors
        self._n = n
        self._pad_nan = (NAN,) * (T.MAX_ROTORS - n)
        self._pad_zero = (0.0,) * (T.MAX_ROTORS - n)
        self._pad_outputs = (0.0,) * (16 - n)
        dist = sim.plant.disturbance
        self._sinusoid = dist if isinstance(dist, SinusoidDisturbance) else None
        sim.vehicle.on_arming = self._on_arming
        sim.params.add_listener(self._on_parameter)

    # -- what the vehicle tells us ----------------------------------------------------------------

    @property
    def recording(self) -> bool:
        """Whether a log file is open and taking data."""
        return self._w is not None and not self._closing

    def _on_arming(self, armed: bool, why: str) -> None:
        if armed:
            if self._w is not None:  # re-armed before the last log was closed
                self._finish()
            self._open()
        elif self._w is not None and not self._closing:
            self._disarm_reason = ARM_DISARM_REASON.get(why, 0)
            self._write_status(self.sim.t_us, force=True)
            self._write_land(self.sim.t_us)
            self._closing = True

    def _on_parameter(self, name: str, value: float | int) -> None:
        if self._w is not None:
            self._w.parameter_changed(name, value)

    def statustext(self, severity: int, text: str) -> None:
        """A STATUSTEXT the vehicle sent: a logged message of that level (0 EMERGENCY .. 7 DEBUG)."""
        if self._w is not None:
            self._w.log(int(severity), self.sim.t_us, text)

    # -- the loop's calls -------------------------------------------------------------------------

    def step(self) -> None:
        """After every physics step: the samples due at the new time (module docstring)."""
        if self._w is None or self._closing:
            return
        sim = self.sim
        t = sim.t_us
        if t < self._next:
            if t + sim.dt_us >= self._next:  # the next step is due: keep this rate for d(omega)/dt
                self._prev_omega = sim.state.omega.tolist()
            return
        self._write_due(t)

    def poll(self) -> None:
        """Once per loop iteration, after the notices went out: close a disarmed flight's log,
        and report a writer that failed (stderr once by the writer, a STATUSTEXT here)."""
        w = self._w
        if w is None:
            return
        if w.failed and not self._failure_reported:
            self._failure_reported = True
            self.sim.vehicle.notify(Severity.WARNING, f"Logging stopped: {w.error}"[:150])
        if self._closing:
            self._finish()

    def close(self) -> None:
        """Close the open log, if any (SIGINT/SIGTERM, the end of the run)."""
        if self._w is not None:
            if not self._closing:
                self._write_status(self.sim.t_us, force=True)
            self._finish()

    # -- files ------------------------------------------------------------------------------------

    def _open(self) -> None:
        sim = self.sim
        t = sim.t_us
        params = {name: sim.params[name] for name in sim.params.names}
        try:
            self._w = open_log(self.directory, t, TOPICS, info=self.info, parameters=params, utc=datetime.now(UTC))
        except ULogError as e:
            log.warning("flight log not started: %s (the flight goes on)", e)
            sim.vehicle.notify(Severity.WARNING, f"Logging not started: {e}"[:150])
            self._w = None
            return
        self.paths.append(self._w.path)
        log.info("flight log %s", self._w.path)
        self._closing = False
        self._failure_reported = False
        self._armed_at = t
        self._takeoff_at = 0 if sim.vehicle.landed else t
        self._disarm_reason = 0
        self._nav_at = t
        self._last_mode = sim.vehicle.mode
        self._last_landed = sim.vehicle.landed
        self._last_status = ()
        self._prev_omega = sim.state.omega.tolist()
        # Every group due now (vehicle_status from the change check); _write_due sets the next times.
        self._due = [t, t, t, t, t + STATUS_US, t]
        self._next = t
        self._write_due(t)

    def _finish(self) -> None:
        w, self._w = self._w, None
        self._closing = False
        if w is None:
            return
        stats = w.close()
        if stats.failed:
            log.warning("flight log %s is incomplete: %s", stats.path, stats.error)
        elif stats.dropped:
            log.warning("flight log %s: %d samples dropped (disk too slow)", stats.path, stats.dropped)
        log.info("flight log %s closed: %d bytes", stats.path, stats.bytes_written)

    # -- samples ----------------------------------------------------------------------------------

    def _write_due(self, t: int) -> None:
        due = self._due
        # What several topics share, once: the position set-point flown and the attitude quaternion.
        sp = self.sim.vehicle.control_setpoint()
        q = quat_from_matrix(self.sim.state.R).tolist()
        if t >= due[0]:
            due[0] = _next_time(due[0], FAST_US, t)
            self._write_fast(t, q)
            self._check_status(t)
        if t >= due[1]:
            due[1] = _next_time(due[1], ATTITUDE_US, t)
            self._write_attitude(t, q)
        if t >= due[2]:
            due[2] = _next_time(due[2], POSITION_US, t)
            self._write_position(t, sp)
        if t >= due[3]:
            due[3] = _next_time(due[3], SLOW_US, t)
            self._write_slow(t, sp)
        if t >= due[4]:
            due[4] = _next_time(due[4], STATUS_US, t)
            self._write_status(t, force=True)
        if t >= due[5]:
            due[5] = _next_time(due[5], LAND_US, t)
            self._write_land(t)
        self._next = min(due)

    def _check_status(self, t: int) -> None:
        """vehicle_status and vehicle_land_detected on change (checked at the fast rate)."""
        v = self.sim.vehicle
        if v.mode is not self._last_mode:
            self._last_mode = v.mode
            self._nav_at = t
        landed = v.landed
        if landed != self._last_landed:
            self._last_landed = landed
            if not landed and self._takeoff_at == 0:
                self._takeoff_at = t
            self._write_land(t)
        self._write_status(t, force=False)

    def _write_fast(self, t: int, q: list[float]) -> None:
        w = self._w
        assert w is not None
        sim = self.sim
        s = sim.state
        omega = s.omega.tolist()
        p = self._prev_omega
        inv_dt = 1e6 / sim.dt_us
        deriv = ((omega[0] - p[0]) * inv_dt, (omega[1] - p[1]) * inv_dt, (omega[2] - p[2]) * inv_dt)
        w.write(T.VEHICLE_ANGULAR_VELOCITY, t, _ANG_VEL((t, *omega, *deriv)))
        act = sim.actuation
        thrust = act.thrust
        # The rate loop's set-point and output of the last step (the attitude loop's output or the
        # companion's rates; the torque before allocation); NaN when it did not run (direct motors, idle).
        rates = act.rate_setpoint
        if rates is not None:
            r = rates.tolist()
            w.write(T.VEHICLE_RATES_SETPOINT, t, _RATES_SP((r[0], r[1], r[2], 0.0, 0.0, -thrust)))
        else:
            w.write(T.VEHICLE_RATES_SETPOINT, t, _RATES_SP((NAN, NAN, NAN, NAN, NAN, NAN)))
        w.write(T.VEHICLE_THRUST_SETPOINT, t, _THRUST_SP((t, 0.0, 0.0, -thrust)))
        torque = act.torque_setpoint
        if torque is not None:
            w.write(T.VEHICLE_TORQUE_SETPOINT, t, _TORQUE_SP((t, *torque.tolist())))
        else:
            w.write(T.VEHICLE_TORQUE_SETPOINT, t, _TORQUE_SP((t, NAN, NAN, NAN)))
        orth = _orthogonality_error(s.R.ravel().tolist())
        cmds = act.commands.tolist()
        w.write(
            T.SIM_GROUND_TRUTH,
            t,
            _TRUTH(
                (
                    *s.position.tolist(),
                    *s.velocity.tolist(),
                    *q,
                    *omega,
                    *s.motors.tolist(),
                    *self._pad_zero,
                    *cmds,
                    *self._pad_zero,
                    self._n,
                    orth,
                )
            ),
        )
        d = self._disturbance(sim.t)
        w.write(T.SIM_DISTURBANCE, t, _DIST((*d, 0.0, 0.0, 0.0)))

    def _disturbance(self, t_s: float) -> tuple[float, float, float]:
        """D(t) (N m, body FRD) at the sample time: what the plant applies over the next step."""
        if self._sinusoid is not None:
            return self._sinusoid.value_floats(t_s)
        dist = self.sim.plant.disturbance
        if dist is None:
            return (0.0, 0.0, 0.0)
        x, y, z = np.asarray(dist(t_s, self.sim.state), dtype=float).tolist()  # a custom callable (tests)
        return (x, y, z)

    def _write_attitude(self, t: int, q: list[float]) -> None:
        w = self._w
        assert w is not None
        w.write(T.VEHICLE_ATTITUDE, t, _ATT((t, *q)))
        # What the attitude loop tracked in the last step: the position loop's output in position
        # control, the companion's set-point in offboard attitude; NaN when it did not run.
        sp = self.sim.actuation.attitude_setpoint
        if sp is not None:
            qd = sp.q.tolist()
            norm = math.sqrt(qd[0] ** 2 + qd[1] ** 2 + qd[2] ** 2 + qd[3] ** 2)
            qd = [x / norm for x in qd]
            roll, pitch, yaw = _euler(qd)
            w.write(
                T.VEHICLE_ATTITUDE_SETPOINT,
                t,
                _ATT_SP((roll, pitch, yaw, sp.yaw_rate, *qd, 0.0, 0.0, -sp.thrust)),
            )
        else:
            w.write(T.VEHICLE_ATTITUDE_SETPOINT, t, _ATT_SP((NAN, NAN, NAN, NAN, *_NAN4, *_NAN3)))

    def _write_position(self, t: int, sp: Setpoint | None) -> None:
        w = self._w
        assert w is not None
        sim = self.sim
        s = sim.state
        x, y, z = s.position.tolist()
        vx, vy, vz = s.velocity.tolist()
        ax, ay, az = sim.acceleration.tolist()
        r = s.R.tolist()
        heading = math.atan2(r[1][0], r[0][0])
        h = self.home
        w.write(
            T.VEHICLE_LOCAL_POSITION,
            t,
            _LPOS(
                (t, True, True, True, True, x, y, z, vx, vy, vz, vz, ax, ay, az, heading, NAN, True, True, True)
                + (self._armed_at, h.lat, h.lon, h.alt, -z, True)
            ),
        )
        if isinstance(sp, PositionSetpoint):
            pos, vel, acc = sp.position.tolist(), sp.velocity.tolist(), sp.acceleration.tolist()
            w.write(
                T.VEHICLE_LOCAL_POSITION_SETPOINT,
                t,
                _LPOS_SP((*pos, *vel, *acc, *_NAN3, sp.yaw, sp.yaw_rate)),
            )
        else:
            w.write(T.VEHICLE_LOCAL_POSITION_SETPOINT, t, _LPOS_SP((*_NAN3, *_NAN3, *_NAN3, *_NAN3, NAN, NAN)))
        cmds = sim.actuation.commands.tolist()
        w.write(T.ACTUATOR_MOTORS, t, _MOTORS((t, *cmds, *self._pad_nan)))
        pwm = [PWM_MIN_US + PWM_RANGE_US * u for u in cmds]
        w.write(T.ACTUATOR_OUTPUTS, t, _OUTPUTS((self._n, *pwm, *self._pad_outputs)))

    def _write_slow(self, t: int, sp: Setpoint | None) -> None:
        w = self._w
        assert w is not None
        sim = self.sim
        if isinstance(sp, PositionSetpoint):
            pos, vel, acc = sp.position.tolist(), sp.velocity.tolist(), sp.acceleration.tolist()
            w.write(T.TRAJECTORY_SETPOINT, t, _TRAJ_SP((*pos, *vel, *acc, *_NAN3, sp.yaw, sp.yaw_rate)))
        else:
            w.write(T.TRAJECTORY_SETPOINT, t, _TRAJ_SP((*_NAN3, *_NAN3, *_NAN3, *_NAN3, NAN, NAN)))
        n, e, d = sim.state.position.tolist()
        lat, lon, alt = self.home.to_global(n, e, d)
        w.write(T.VEHICLE_GLOBAL_POSITION, t, _GPOS((t, lat, lon, alt, NAN, NAN)))
        w.write(T.BATTERY_STATUS, t, self._battery)

    def _write_status(self, t: int, force: bool) -> None:
        w = self._w
        if w is None:
            return
        v = self.sim.vehicle
        armed = v.armed
        nav = NAV_STATE[v.mode]
        key = (armed, nav, v.failsafe)
        if not force and key == self._last_status:
            return
        self._last_status = key
        checks = True if armed else v.can_arm(self.sim.state)
        w.write(
            T.VEHICLE_STATUS,
            t,
            _STATUS(
                (
                    self._armed_at,
                    self._takeoff_at,
                    ARMING_STATE_ARMED if armed else ARMING_STATE_DISARMED,
                    4,  # latest_arming_reason: COMMAND_EXTERNAL (the only way to arm here)
                    self._disarm_reason,
                    self._nav_at,
                    nav,
                    nav,
                    VALID_NAV_STATES_MASK,
                    CAN_SET_NAV_STATES_MASK,
                    VEHICLE_TYPE_ROTARY_WING,
                    v.failsafe,
                    MAV_TYPE_QUADROTOR,
                    self.sysid,
                    self.compid,
                    True,
                    True,
                    checks,
                )
            ),
        )

    def _write_land(self, t: int) -> None:
        w = self._w
        if w is None:
            return
        v = self.sim.vehicle
        landed = v.landed
        w.write(T.VEHICLE_LAND_DETECTED, t, _LAND((landed, landed, landed, v.mode is Mode.LAND, landed, landed)))


def _next_time(due: int, interval: int, t: int) -> int:
    """The next multiple of ``interval`` after ``due`` that is past ``t`` (a long step skips samples)."""
    nxt = due + interval
    return nxt if nxt > t else t + interval


def _orthogonality_error(r: Sequence[float]) -> float:
    """``max |R^T R - I|`` of the row-major 3x3 ``r`` (simlog.py's ``orth_err``), in floats."""
    c0, c1, c2 = r[0::3], r[1::3], r[2::3]  # columns
    d = (
        c0[0] * c0[0] + c0[1] * c0[1] + c0[2] * c0[2] - 1.0,
        c1[0] * c1[0] + c1[1] * c1[1] + c1[2] * c1[2] - 1.0,
        c2[0] * c2[0] + c2[1] * c2[1] + c2[2] * c2[2] - 1.0,
        c0[0] * c1[0] + c0[1] * c1[1] + c0[2] * c1[2],
        c0[0] * c2[0] + c0[1] * c2[1] + c0[2] * c2[2],
        c1[0] * c2[0] + c1[1] * c2[1] + c1[2] * c2[2],
    )
    return max(map(abs, d))


def _euler(q: Sequence[float]) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of the unit quaternion ``(w, x, y, z)`` (PX4 ``matrix::Eulerf``)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


__all__ = ["TOPICS", "FlightLog", "check_log_directory", "software_version"]
