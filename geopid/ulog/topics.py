"""The topics a flight log carries: PX4's (v1.15 field lists) and the simulator's own.

Each PX4 topic is its ``msg/<Name>.msg`` of PX4 v1.15 (cited beside it: PX4-Autopilot, mirrored
in PX4/px4_msgs tag v1.15.4), fields in the ``.msg`` order and under PX4's names, constants left
out; :class:`~geopid.ulog.format.Topic` lays them out as PX4 does, so Flight Review, PlotJuggler
and Foxglove find them where they look. Units and frames in the comments: world NED, body FRD,
``q`` a Hamilton quaternion (w, x, y, z) rotating body FRD to world NED (docs/ARCHITECTURE.md
section 2); ``timestamp`` fields are microseconds in the log's time base.

A sample is the tuple of :attr:`Topic.value_names` after the timestamp; build it with
``TOPIC.composer("x", "y", ...)`` once and call that per sample.
"""

from __future__ import annotations

from typing import Final

from geopid.ulog.format import BOOL, F32, F64, I32, U8, U16, U32, U64, Field, Topic

_V115 = "PX4 v1.15 msg/{}.msg"

# -- estimator outputs ---------------------------------------------------------------------------

VEHICLE_ATTITUDE: Final = Topic(
    "vehicle_attitude",
    [
        Field("timestamp", U64),  # us, publication time
        Field("timestamp_sample", U64),  # us, time of the data it is computed from
        Field("q", F32, 4),  # quaternion w,x,y,z: body FRD -> world NED
        Field("delta_q_reset", F32, 4),  # quaternion change at the last estimator reset
        Field("quat_reset_counter", U8),  # counts those resets
    ],
    source=_V115.format("VehicleAttitude"),
)

VEHICLE_ANGULAR_VELOCITY: Final = Topic(
    "vehicle_angular_velocity",
    [
        Field("timestamp", U64),  # us
        Field("timestamp_sample", U64),  # us, gyro sample time
        Field("xyz", F32, 3),  # rad/s, body FRD, bias corrected
        Field("xyz_derivative", F32, 3),  # rad/s^2, body FRD
    ],
    source=_V115.format("VehicleAngularVelocity"),
)

VEHICLE_LOCAL_POSITION: Final = Topic(
    "vehicle_local_position",
    [
        Field("timestamp", U64),  # us
        Field("timestamp_sample", U64),  # us
        Field("xy_valid", BOOL),
        Field("z_valid", BOOL),
        Field("v_xy_valid", BOOL),
        Field("v_z_valid", BOOL),
        Field("x", F32),  # m, world NED north (origin: the estimator's reference point)
        Field("y", F32),  # m, east
        Field("z", F32),  # m, down
        Field("delta_xy", F32, 2),  # m, x/y jump at the last reset
        Field("xy_reset_counter", U8),
        Field("delta_z", F32),  # m
        Field("z_reset_counter", U8),
        Field("vx", F32),  # m/s, world NED
        Field("vy", F32),  # m/s
        Field("vz", F32),  # m/s
        Field("z_deriv", F32),  # m/s, d(z)/dt
        Field("delta_vxy", F32, 2),  # m/s, velocity jump at the last reset
        Field("vxy_reset_counter", U8),
        Field("delta_vz", F32),  # m/s
        Field("vz_reset_counter", U8),
        Field("ax", F32),  # m/s^2, world NED
        Field("ay", F32),  # m/s^2
        Field("az", F32),  # m/s^2
        Field("heading", F32),  # rad, yaw in -pi..pi
        Field("heading_var", F32),  # rad^2
        Field("unaided_heading", F32),  # rad, gyro integration only
        Field("delta_heading", F32),  # rad, at the last reset
        Field("heading_reset_counter", U8),
        Field("heading_good_for_control", BOOL),
        Field("tilt_var", F32),  # rad^2
        Field("xy_global", BOOL),  # ref_lat/ref_lon valid
        Field("z_global", BOOL),  # ref_alt valid
        Field("ref_timestamp", U64),  # us, when the reference point was set
        Field("ref_lat", F64),  # deg, WGS84 latitude of the NED origin
        Field("ref_lon", F64),  # deg
        Field("ref_alt", F32),  # m AMSL
        Field("dist_bottom", F32),  # m, height above the ground below
        Field("dist_bottom_valid", BOOL),
        Field("dist_bottom_sensor_bitfield", U8),  # 1 range sensor, 2 flow
        Field("eph", F32),  # m, 1-sigma horizontal position
        Field("epv", F32),  # m, 1-sigma vertical position
        Field("evh", F32),  # m/s, 1-sigma horizontal velocity
        Field("evv", F32),  # m/s, 1-sigma vertical velocity
        Field("dead_reckoning", BOOL),
        Field("vxy_max", F32),  # m/s, 0: no limit
        Field("vz_max", F32),  # m/s, 0: no limit
        Field("hagl_min", F32),  # m, 0: no limit
        Field("hagl_max", F32),  # m, 0: no limit
    ],
    source=_V115.format("VehicleLocalPosition"),
)

VEHICLE_GLOBAL_POSITION: Final = Topic(
    "vehicle_global_position",
    [
        Field("timestamp", U64),  # us
        Field("timestamp_sample", U64),  # us
        Field("lat", F64),  # deg, WGS84
        Field("lon", F64),  # deg
        Field("alt", F32),  # m AMSL
        Field("alt_ellipsoid", F32),  # m above the WGS84 ellipsoid
        Field("delta_alt", F32),  # m, at the last reset
        Field("lat_lon_reset_counter", U8),
        Field("alt_reset_counter", U8),
        Field("eph", F32),  # m, 1-sigma horizontal
        Field("epv", F32),  # m, 1-sigma vertical
        Field("terrain_alt", F32),  # m AMSL
        Field("terrain_alt_valid", BOOL),
        Field("dead_reckoning", BOOL),
    ],
    source=_V115.format("VehicleGlobalPosition"),
)

# -- setpoints -----------------------------------------------------------------------------------

VEHICLE_ATTITUDE_SETPOINT: Final = Topic(
    "vehicle_attitude_setpoint",
    [
        Field("timestamp", U64),  # us
        Field("roll_body", F32),  # rad, Euler roll of q_d (NaN where not used)
        Field("pitch_body", F32),  # rad
        Field("yaw_body", F32),  # rad
        Field("yaw_sp_move_rate", F32),  # rad/s, user yaw rate command
        Field("q_d", F32, 4),  # desired quaternion w,x,y,z: body FRD -> world NED
        Field("thrust_body", F32, 3),  # normalized [-1, 1], body FRD (multicopter: z = -throttle)
        Field("reset_integral", BOOL),
        Field("fw_control_yaw_wheel", BOOL),
    ],
    source=_V115.format("VehicleAttitudeSetpoint"),
)

VEHICLE_RATES_SETPOINT: Final = Topic(
    "vehicle_rates_setpoint",
    [
        Field("timestamp", U64),  # us
        Field("roll", F32),  # rad/s, body FRD x
        Field("pitch", F32),  # rad/s, body y
        Field("yaw", F32),  # rad/s, body z
        Field("thrust_body", F32, 3),  # normalized [-1, 1], body FRD
        Field("reset_integral", BOOL),
    ],
    source=_V115.format("VehicleRatesSetpoint"),
)

VEHICLE_LOCAL_POSITION_SETPOINT: Final = Topic(
    "vehicle_local_position_setpoint",
    [
        Field("timestamp", U64),  # us
        Field("x", F32),  # m, world NED (NaN: not controlled)
        Field("y", F32),  # m
        Field("z", F32),  # m
        Field("vx", F32),  # m/s
        Field("vy", F32),  # m/s
        Field("vz", F32),  # m/s
        Field("acceleration", F32, 3),  # m/s^2, world NED
        Field("thrust", F32, 3),  # normalized thrust vector, world NED
        Field("yaw", F32),  # rad, -pi..pi
        Field("yawspeed", F32),  # rad/s
    ],
    source=_V115.format("VehicleLocalPositionSetpoint"),
)

TRAJECTORY_SETPOINT: Final = Topic(
    "trajectory_setpoint",
    [
        Field("timestamp", U64),  # us
        Field("position", F32, 3),  # m, world NED (NaN: not controlled)
        Field("velocity", F32, 3),  # m/s
        Field("acceleration", F32, 3),  # m/s^2
        Field("jerk", F32, 3),  # m/s^3 (logged only)
        Field("yaw", F32),  # rad, -pi..pi
        Field("yawspeed", F32),  # rad/s about world NED z
    ],
    source=_V115.format("TrajectorySetpoint"),
)

VEHICLE_THRUST_SETPOINT: Final = Topic(
    "vehicle_thrust_setpoint",
    [
        Field("timestamp", U64),  # us
        Field("timestamp_sample", U64),  # us
        Field("xyz", F32, 3),  # normalized [-1, 1] along body FRD x, y, z
    ],
    source=_V115.format("VehicleThrustSetpoint"),
)

VEHICLE_TORQUE_SETPOINT: Final = Topic(
    "vehicle_torque_setpoint",
    [
        Field("timestamp", U64),  # us
        Field("timestamp_sample", U64),  # us
        Field("xyz", F32, 3),  # normalized torque about body FRD x, y, z
    ],
    source=_V115.format("VehicleTorqueSetpoint"),
)

# -- actuators -----------------------------------------------------------------------------------

ACTUATOR_MOTORS: Final = Topic(
    "actuator_motors",
    [
        Field("timestamp", U64),  # us
        Field("timestamp_sample", U64),  # us, of the control input it answers
        Field("reversible_flags", U16),  # bit i: motor i is reversible
        Field("control", F32, 12),  # [-1, 1] per motor (1 full thrust); NaN: disarmed
    ],
    source=_V115.format("ActuatorMotors"),
)

ACTUATOR_OUTPUTS: Final = Topic(
    "actuator_outputs",
    [
        Field("timestamp", U64),  # us
        Field("noutputs", U32),  # outputs in use
        Field("output", F32, 16),  # natural output units (PWM us; SITL's actuator_outputs_sim: [-1, 1])
    ],
    source=_V115.format("ActuatorOutputs"),
)

# -- state machines ------------------------------------------------------------------------------

VEHICLE_STATUS: Final = Topic(
    "vehicle_status",
    [
        Field("timestamp", U64),  # us
        Field("armed_time", U64),  # us, when armed
        Field("takeoff_time", U64),  # us
        Field("arming_state", U8),  # 1 disarmed, 2 armed
        Field("latest_arming_reason", U8),
        Field("latest_disarming_reason", U8),
        Field("nav_state_timestamp", U64),  # us, when nav_state became active
        Field("nav_state_user_intention", U8),  # the mode the user chose
        Field("nav_state", U8),  # the active mode (NAVIGATION_STATE_*)
        Field("executor_in_charge", U8),  # 0: the autopilot
        Field("valid_nav_states_mask", U32),
        Field("can_set_nav_states_mask", U32),
        Field("failure_detector_status", U16),  # bitmask
        Field("hil_state", U8),
        Field("vehicle_type", U8),  # 1 rotary wing
        Field("failsafe", BOOL),
        Field("failsafe_and_user_took_over", BOOL),
        Field("failsafe_defer_state", U8),
        Field("gcs_connection_lost", BOOL),
        Field("gcs_connection_lost_counter", U8),
        Field("high_latency_data_link_lost", BOOL),
        Field("is_vtol", BOOL),
        Field("is_vtol_tailsitter", BOOL),
        Field("in_transition_mode", BOOL),
        Field("in_transition_to_fw", BOOL),
        Field("system_type", U8),  # MAV_TYPE
        Field("system_id", U8),  # MAVLink system id
        Field("component_id", U8),  # MAVLink component id
        Field("safety_button_available", BOOL),
        Field("safety_off", BOOL),
        Field("power_input_valid", BOOL),
        Field("usb_connected", BOOL),
        Field("open_drone_id_system_present", BOOL),
        Field("open_drone_id_system_healthy", BOOL),
        Field("parachute_system_present", BOOL),
        Field("parachute_system_healthy", BOOL),
        Field("avoidance_system_required", BOOL),
        Field("avoidance_system_valid", BOOL),
        Field("rc_calibration_in_progress", BOOL),
        Field("calibration_enabled", BOOL),
        Field("pre_flight_checks_pass", BOOL),
    ],
    source=_V115.format("VehicleStatus"),
)

VEHICLE_LAND_DETECTED: Final = Topic(
    "vehicle_land_detected",
    [
        Field("timestamp", U64),  # us
        Field("freefall", BOOL),
        Field("ground_contact", BOOL),  # stage 1
        Field("maybe_landed", BOOL),  # stage 2
        Field("landed", BOOL),  # stage 3
        Field("in_ground_effect", BOOL),
        Field("in_descend", BOOL),
        Field("has_low_throttle", BOOL),
        Field("vertical_movement", BOOL),
        Field("horizontal_movement", BOOL),
        Field("rotational_movement", BOOL),
        Field("close_to_ground_or_skipped_check", BOOL),
        Field("at_rest", BOOL),
    ],
    source=_V115.format("VehicleLandDetected"),
)

BATTERY_STATUS: Final = Topic(
    "battery_status",
    [
        Field("timestamp", U64),  # us
        Field("connected", BOOL),
        Field("voltage_v", F32),  # V, 0 unknown
        Field("voltage_filtered_v", F32),  # V
        Field("current_a", F32),  # A, -1 unknown
        Field("current_filtered_a", F32),  # A
        Field("current_average_a", F32),  # A
        Field("discharged_mah", F32),  # mAh
        Field("remaining", F32),  # 1 full .. 0 empty, -1 unknown
        Field("scale", F32),  # power scaling factor >= 1
        Field("time_remaining_s", F32),  # s, NaN unknown
        Field("temperature", F32),  # degC, NaN unknown
        Field("cell_count", U8),
        Field("source", U8),
        Field("priority", U8),
        Field("capacity", U16),  # mAh
        Field("cycle_count", U16),
        Field("average_time_to_empty", U16),  # min
        Field("serial_number", U16),
        Field("manufacture_date", U16),
        Field("state_of_health", U16),  # %
        Field("max_error", U16),  # %
        Field("id", U8),
        Field("interface_error", U16),
        Field("voltage_cell_v", F32, 14),  # V per cell
        Field("max_cell_voltage_delta", F32),  # V
        Field("is_powering_off", BOOL),
        Field("is_required", BOOL),
        Field("faults", U16),  # bitmask
        Field("custom_faults", U32),  # bitmask
        Field("warning", U8),  # 0 none .. (BATTERY_WARNING_*)
        Field("mode", U8),
        Field("average_power", F32),  # W
        Field("available_energy", F32),  # Wh
        Field("full_charge_capacity_wh", F32),  # Wh
        Field("remaining_capacity_wh", F32),  # Wh
        Field("design_capacity", F32),  # Wh
        Field("average_time_to_full", U16),  # min
        Field("over_discharge_count", U16),
        Field("nominal_voltage", F32),  # V
    ],
    source=_V115.format("BatteryStatus"),
)

# -- sensors -------------------------------------------------------------------------------------

SENSOR_COMBINED: Final = Topic(
    "sensor_combined",
    [
        Field("timestamp", U64),  # us, also the gyro sample time
        Field("gyro_rad", F32, 3),  # rad/s, body FRD, mean over the sample period
        Field("gyro_integral_dt", U32),  # us
        Field("accelerometer_timestamp_relative", I32),  # us, accel time - timestamp (0x7fffffff: invalid)
        Field("accelerometer_m_s2", F32, 3),  # m/s^2, body FRD specific force
        Field("accelerometer_integral_dt", U32),  # us
        Field("accelerometer_clipping", U8),  # bits 1 x, 2 y, 4 z
        Field("gyro_clipping", U8),
        Field("accel_calibration_count", U8),
        Field("gyro_calibration_count", U8),
    ],
    source=_V115.format("SensorCombined"),
)

# PX4 v1.15 msg/SensorGps.msg, "# TOPICS sensor_gps vehicle_gps_position".
VEHICLE_GPS_POSITION: Final = Topic(
    "vehicle_gps_position",
    [
        Field("timestamp", U64),  # us
        Field("timestamp_sample", U64),  # us
        Field("device_id", U32),
        Field("latitude_deg", F64),  # deg, WGS84
        Field("longitude_deg", F64),  # deg
        Field("altitude_msl_m", F64),  # m AMSL
        Field("altitude_ellipsoid_m", F64),  # m above the ellipsoid
        Field("s_variance_m_s", F32),  # m/s, speed accuracy
        Field("c_variance_rad", F32),  # rad, course accuracy
        Field("fix_type", U8),  # 0-1 none, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed
        Field("eph", F32),  # m, horizontal accuracy
        Field("epv", F32),  # m, vertical accuracy
        Field("hdop", F32),
        Field("vdop", F32),
        Field("noise_per_ms", I32),
        Field("automatic_gain_control", U16),
        Field("jamming_state", U8),  # 0 unknown, 1 ok, 2 warning, 3 critical
        Field("jamming_indicator", I32),
        Field("spoofing_state", U8),  # as jamming_state
        Field("vel_m_s", F32),  # m/s, ground speed
        Field("vel_n_m_s", F32),  # m/s, north
        Field("vel_e_m_s", F32),  # m/s, east
        Field("vel_d_m_s", F32),  # m/s, down
        Field("cog_rad", F32),  # rad, course over ground, -pi..pi
        Field("vel_ned_valid", BOOL),
        Field("timestamp_time_relative", I32),  # us, UTC time's sample - timestamp
        Field("time_utc_usec", U64),  # us since the Unix epoch, 0 unknown
        Field("satellites_used", U8),
        Field("heading", F32),  # rad, dual-antenna heading, NaN unknown
        Field("heading_offset", F32),  # rad
        Field("heading_accuracy", F32),  # rad
        Field("rtcm_injection_rate", F32),  # Hz
        Field("selected_rtcm_instance", U8),
        Field("rtcm_crc_failed", BOOL),
        Field("rtcm_msg_used", U8),
    ],
    source=_V115.format("SensorGps"),
)

# -- ground truth under PX4's names (the "# TOPICS" lines of the same .msg files) ------------------

VEHICLE_ATTITUDE_GROUNDTRUTH: Final = VEHICLE_ATTITUDE.renamed("vehicle_attitude_groundtruth")
VEHICLE_ANGULAR_VELOCITY_GROUNDTRUTH: Final = VEHICLE_ANGULAR_VELOCITY.renamed("vehicle_angular_velocity_groundtruth")
VEHICLE_LOCAL_POSITION_GROUNDTRUTH: Final = VEHICLE_LOCAL_POSITION.renamed("vehicle_local_position_groundtruth")
VEHICLE_GLOBAL_POSITION_GROUNDTRUTH: Final = VEHICLE_GLOBAL_POSITION.renamed("vehicle_global_position_groundtruth")

# -- the simulator's own topics (no PX4 topic carries them) ---------------------------------------

MAX_ROTORS: Final = 12  # as actuator_motors.control

SIM_GROUND_TRUTH: Final = Topic(
    "sim_ground_truth",
    [
        Field("timestamp", U64),  # us, simulated time
        Field("position", F64, 3),  # m, world NED, the plant's state (full precision)
        Field("velocity", F64, 3),  # m/s, world NED
        Field("q", F64, 4),  # quaternion w,x,y,z: body FRD -> world NED
        Field("omega", F64, 3),  # rad/s, body FRD
        Field("rotor_thrust", F32, MAX_ROTORS),  # delivered thrust per rotor, normalized
        Field("rotor_command", F32, MAX_ROTORS),  # commanded per rotor, normalized
        Field("n_rotors", U8),
        Field("orth_err", F64),  # max |R^T R - I| of the plant's rotation matrix
    ],
    source="geopid: the plant state of sim_bridge's --log CSV",
)

SIM_DISTURBANCE: Final = Topic(
    "sim_disturbance",
    [
        Field("timestamp", U64),  # us, simulated time
        Field("torque", F32, 3),  # N m, body FRD: D of the paper's (22), held over the step
        Field("force", F32, 3),  # N, world NED (0 while the plant has no force disturbance)
    ],
    source="geopid: sim_bridge.plant.disturbance",
)

PX4_TOPICS: Final[tuple[Topic, ...]] = (
    VEHICLE_ATTITUDE,
    VEHICLE_ATTITUDE_SETPOINT,
    VEHICLE_RATES_SETPOINT,
    VEHICLE_ANGULAR_VELOCITY,
    VEHICLE_LOCAL_POSITION,
    VEHICLE_LOCAL_POSITION_SETPOINT,
    TRAJECTORY_SETPOINT,
    VEHICLE_GLOBAL_POSITION,
    ACTUATOR_MOTORS,
    ACTUATOR_OUTPUTS,
    VEHICLE_THRUST_SETPOINT,
    VEHICLE_TORQUE_SETPOINT,
    VEHICLE_STATUS,
    VEHICLE_LAND_DETECTED,
    BATTERY_STATUS,
    SENSOR_COMBINED,
    VEHICLE_GPS_POSITION,
)
GROUNDTRUTH_TOPICS: Final[tuple[Topic, ...]] = (
    VEHICLE_ATTITUDE_GROUNDTRUTH,
    VEHICLE_ANGULAR_VELOCITY_GROUNDTRUTH,
    VEHICLE_LOCAL_POSITION_GROUNDTRUTH,
    VEHICLE_GLOBAL_POSITION_GROUNDTRUTH,
)
SIM_TOPICS: Final[tuple[Topic, ...]] = (SIM_GROUND_TRUTH, SIM_DISTURBANCE)
ALL_TOPICS: Final[tuple[Topic, ...]] = PX4_TOPICS + GROUNDTRUTH_TOPICS + SIM_TOPICS
