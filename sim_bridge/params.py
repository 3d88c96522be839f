"""The vehicle's parameter table: PX4 names, PX4 types, PX4 defaults.

Values are stored in PX4's own units (those of the parameter's documentation:
degrees where PX4 uses degrees, seconds, metres, normalized thrust). Each entry
has a PX4 type, ``INT32`` or ``REAL32`` (``MAV_PARAM_TYPE_INT32`` = 6,
``MAV_PARAM_TYPE_REAL32`` = 9), a range, and a read-only flag for the values that
describe the simulated hardware (mass, rotor geometry, system id).

This module knows nothing of MAVLink encodings; the endpoint does the
bytewise packing of integers into PARAM_VALUE's float field
(:func:`encode_bytewise` / :func:`decode_bytewise` below are the helpers it uses).
Like PX4 (``src/lib/parameters``), the list order is sorted by name, and the
index of a parameter is its position in that order.

Sources of the defaults:

* commander: ``src/modules/commander/commander_params.c`` (``COM_OF_LOSS_T`` 1.0 s,
  ``COM_OBL_RC_ACT`` 0, ``COM_DISARM_LAND`` 2.0 s, ``COM_DISARM_PRFLT`` 10.0 s,
  ``COM_FAIL_ACT_T`` 5.0 s);
* navigator: ``MIS_TAKEOFF_ALT`` 2.5 m (``mission_params.c``);
* ``SYS_FAILURE_EN`` 0: MAV_CMD_INJECT_FAILURE refused until set to 1 (PX4 ``failure_injection``);
* mc_pos_control, mc_att_control, mc_rate_control: the defaults in
  :mod:`geopid.px4` (which cite PX4's ``*_params.yaml``);
* ``MPC_TKO_SPEED`` 1.5 m/s, ``MPC_LAND_SPEED`` 0.7 m/s
  (``multicopter_takeoff_land_params.yaml`` / ``mc_pos_control_params.c``);
* ``MPC_THR_HOVER`` and ``THR_MDL_FAC`` from the airframe (PX4 would have them
  tuned for the frame; here they are exact).

``SIM_*`` names are ours (no PX4 equivalent): ``SIM_ARM_TILT`` (deg), the largest
tilt at which the preflight check lets the vehicle arm, ``SIM_VEH_MASS`` (kg), and
``SIM_LS_DELAY`` (lockstep ticks, default 0): in lockstep, each offboard set-point
takes effect that many ticks after the tick it answered (a deterministic link
latency for studies; the tick itself is still released at once).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

from pymavlink.dialects.v20 import common as mavlink2

from geopid.px4 import attitude_control as pxa
from geopid.px4 import position_control as pxp
from geopid.px4 import rate_control as pxr
from geopid.px4.thrust_mapping import hover_thrust
from mixer.airframe import Airframe

# PX4 mc_pos_control_params.c: MPC_THR_HOVER min 0.1, max 0.8 (normalised thrust).
HOVER_THRUST_RANGE = (0.1, 0.8)

ParamType = Literal["INT32", "REAL32"]

#: MAV_PARAM_TYPE values of the two PX4 types (MAVLink common.xml).
MAV_PARAM_TYPE = {"INT32": mavlink2.MAV_PARAM_TYPE_INT32, "REAL32": mavlink2.MAV_PARAM_TYPE_REAL32}

# PX4 parameter ids are at most 16 characters (PARAM_VALUE.param_id).
_MAX_NAME = 16


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Attributes:
        name: PX4 name (<= 16 characters).
        type: ``"INT32"`` or ``"REAL32"``.
        default: value at start (PX4 units).
        minimum, maximum: accepted range (inclusive).
        read_only: a value of the simulated hardware; sets are refused.
        description: one line, with the unit.
    """

    name: str
    type: ParamType
    default: float
    minimum: float
    maximum: float
    read_only: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= _MAX_NAME:
            raise ValueError(f"parameter name {self.name!r}: 1 to {_MAX_NAME} characters")
        if self.type not in MAV_PARAM_TYPE:
            raise ValueError(f"{self.name}: type must be INT32 or REAL32, got {self.type!r}")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")


class ParamError(ValueError):
    """A refused parameter set; the message is fit for a STATUSTEXT."""


class ParamTable:
    """Name -> value store with PX4 types and ranges, sorted by name.

    ``on_change`` callbacks run after every accepted set with ``(name, value)``.
    """

    def __init__(self, specs: Iterable[ParamSpec]) -> None:
        ordered = sorted(specs, key=lambda s: s.name)
        self._specs: dict[str, ParamSpec] = {}
        for s in ordered:
            if s.name in self._specs:
                raise ValueError(f"duplicate parameter {s.name}")
            self._specs[s.name] = s
        self._names: tuple[str, ...] = tuple(self._specs)
        self._index = {n: i for i, n in enumerate(self._names)}
        self._values: dict[str, float | int] = {s.name: self._coerce(s, s.default) for s in ordered}
        self._listeners: list[Callable[[str, float | int], None]] = []

    @staticmethod
    def _coerce(spec: ParamSpec, value: float) -> float | int:
        return int(value) if spec.type == "INT32" else float(value)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> float | int:
        return self._values[name]

    @property
    def names(self) -> tuple[str, ...]:
        """All names in index order (sorted)."""
        return self._names

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index(self, name: str) -> int:
        """Index of ``name`` (its position in the sorted list)."""
        return self._index[name]

    def name_at(self, index: int) -> str | None:
        """Name at ``index``, or None when out of range."""
        return self._names[index] if 0 <= index < len(self._names) else None

    def add_listener(self, callback: Callable[[str, float | int], None]) -> None:
        """Call ``callback(name, value)`` after each accepted :meth:`set`."""
        self._listeners.append(callback)

    def set(self, name: str, value: float) -> float | int:
        """Set ``name`` to ``value`` (PX4 units) and return the stored value.

        Raises:
            KeyError: unknown name.
            ParamError: read-only, non-finite, not an integer for INT32, or out of range.
        """
        spec = self._specs[name]
        v = float(value)
        if spec.read_only:
            raise ParamError(f"{name} is read-only in sim-bridge")
        if not math.isfinite(v):
            raise ParamError(f"{name}: value must be finite")
        if spec.type == "INT32" and v != round(v):
            raise ParamError(f"{name}: integer expected, got {v:g}")
        if not spec.minimum <= v <= spec.maximum:
            raise ParamError(f"{name}: {v:g} outside [{spec.minimum:g}, {spec.maximum:g}]")
        stored = self._coerce(spec, v)
        self._values[name] = stored
        for cb in self._listeners:
            cb(name, stored)
        return stored


# -- wire helpers (used by the endpoint) ------------------------------------------------------


def encode_bytewise(value: float | int, ptype: ParamType) -> float:
    """PARAM_VALUE.param_value for ``value``: PX4 copies an INT32's bytes into the float field.

    PX4 ``src/modules/mavlink/mavlink_parameters.cpp`` (``send_param``: ``memcpy`` of
    the int32 into ``param_value``) and MAVSDK's ``ParamValue::set_from_mavlink_param_value_bytewise``
    (used for PX4, ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``). REAL32 is sent as is.
    """
    if ptype == "INT32":
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_bytewise(wire: float, ptype: ParamType) -> float:
    """Value of a PARAM_SET.param_value for a parameter of type ``ptype`` (inverse of :func:`encode_bytewise`)."""
    if ptype == "INT32":
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


# -- the table ---------------------------------------------------------------------------------


def _real(name: str, default: float, lo: float, hi: float, desc: str, read_only: bool = False) -> ParamSpec:
    return ParamSpec(name, "REAL32", float(default), float(lo), float(hi), read_only, desc)


def _int(name: str, default: int, lo: int, hi: int, desc: str, read_only: bool = False) -> ParamSpec:
    return ParamSpec(name, "INT32", float(default), float(lo), float(hi), read_only, desc)


def default_specs(airframe: Airframe, sysid: int, airmode: int = 0) -> list[ParamSpec]:
    """The sim-bridge table for ``airframe`` and MAVLink system id ``sysid``."""
    rp = pxr.RateGains()
    ap = pxa.AttitudeGains()
    specs: list[ParamSpec] = [
        # commander
        _real("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "offboard loss timeout (s)"),
        _int("COM_OBL_RC_ACT", 0, 0, 7, "offboard loss action: 0 pos,1 alt,2 manual,3 RTL,4 land,5 hold (no RC: land)"),
        _real("COM_DISARM_LAND", 2.0, -1.0, 20.0, "auto disarm after landing (s, <0 off)"),
        _real("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "auto disarm if no takeoff after arming (s, <0 off)"),
        _real("COM_FAIL_ACT_T", 5.0, 0.0, 25.0, "failsafe hold before the action (s)"),
        _int("MAV_SYS_ID", sysid, 1, 250, "MAVLink system id", read_only=True),
        _int("MAV_TYPE", 2, 0, 100, "MAV_TYPE (2 quadrotor)", read_only=True),
        _int("MC_AIRMODE", airmode, 0, 2, "airmode 0 off, 1 roll/pitch, 2 roll/pitch/yaw"),
        _real("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "takeoff altitude above ground (m)"),
        _real("MPC_TKO_SPEED", 1.5, 0.5, 5.0, "takeoff climb rate (m/s)"),
        _real("MPC_LAND_SPEED", 0.7, 0.3, 3.0, "landing descent rate (m/s)"),
        # mc_pos_control
        _real("MPC_XY_P", pxp.MPC_XY_P, 0.0, 2.0, "horizontal position P ((m/s)/m)"),
        _real("MPC_Z_P", pxp.MPC_Z_P, 0.0, 1.5, "vertical position P ((m/s)/m)"),
        _real("MPC_XY_VEL_P_ACC", pxp.MPC_XY_VEL_P_ACC, 1.2, 5.0, "horizontal velocity P ((m/s^2)/(m/s))"),
        _real("MPC_XY_VEL_I_ACC", pxp.MPC_XY_VEL_I_ACC, 0.0, 60.0, "horizontal velocity I"),
        _real("MPC_XY_VEL_D_ACC", pxp.MPC_XY_VEL_D_ACC, 0.1, 2.0, "horizontal velocity D"),
        _real("MPC_Z_VEL_P_ACC", pxp.MPC_Z_VEL_P_ACC, 2.0, 15.0, "vertical velocity P"),
        _real("MPC_Z_VEL_I_ACC", pxp.MPC_Z_VEL_I_ACC, 0.2, 3.0, "vertical velocity I"),
        _real("MPC_Z_VEL_D_ACC", pxp.MPC_Z_VEL_D_ACC, 0.0, 2.0, "vertical velocity D"),
        _real("MPC_XY_VEL_MAX", pxp.MPC_XY_VEL_MAX, 0.0, 20.0, "horizontal speed limit (m/s)"),
        _real("MPC_Z_VEL_MAX_UP", pxp.MPC_Z_VEL_MAX_UP, 0.5, 8.0, "climb rate limit (m/s)"),
        _real("MPC_Z_VEL_MAX_DN", pxp.MPC_Z_VEL_MAX_DN, 0.5, 4.0, "descent rate limit (m/s)"),
        _real("MPC_TILTMAX_AIR", pxp.MPC_TILTMAX_AIR, 20.0, 89.0, "tilt limit (deg)"),
        _real("MPC_THR_MIN", pxp.MPC_THR_MIN, 0.05, 1.0, "minimum collective thrust (normalized)"),
        _real("MPC_THR_MAX", pxp.MPC_THR_MAX, 0.0, 1.0, "maximum collective thrust (normalized)"),
        _real("MPC_THR_HOVER", hover_thrust(airframe), *HOVER_THRUST_RANGE, "hover thrust (normalized)"),
        _real("THR_MDL_FAC", airframe.thr_mdl_fac, 0.0, 1.0, "thrust model factor of the onboard mixer"),
        # mc_att_control
        _real("MC_ROLL_P", ap.p[0], 0.0, 12.0, "roll P ((rad/s)/rad)"),
        _real("MC_PITCH_P", ap.p[1], 0.0, 12.0, "pitch P ((rad/s)/rad)"),
        _real("MC_YAW_P", ap.p[2], 0.0, 5.0, "yaw P ((rad/s)/rad)"),
        _real("MC_YAW_WEIGHT", ap.yaw_weight, 0.0, 1.0, "yaw weight"),
        _real("MC_ROLLRATE_MAX", pxa.MC_ROLLRATE_MAX, 0.0, 1800.0, "roll rate limit (deg/s)"),
        _real("MC_PITCHRATE_MAX", pxa.MC_PITCHRATE_MAX, 0.0, 1800.0, "pitch rate limit (deg/s)"),
        _real("MC_YAWRATE_MAX", pxa.MC_YAWRATE_MAX, 0.0, 1800.0, "yaw rate limit (deg/s)"),
        # mc_rate_control
        _real("MC_ROLLRATE_P", rp.p[0], 0.01, 0.5, "roll rate P"),
        _real("MC_ROLLRATE_I", rp.i[0], 0.0, 10.0, "roll rate I"),
        _real("MC_ROLLRATE_D", rp.d[0], 0.0, 0.01, "roll rate D"),
        _real("MC_PITCHRATE_P", rp.p[1], 0.01, 0.6, "pitch rate P"),
        _real("MC_PITCHRATE_I", rp.i[1], 0.0, 10.0, "pitch rate I"),
        _real("MC_PITCHRATE_D", rp.d[1], 0.0, 0.01, "pitch rate D"),
        _real("MC_YAWRATE_P", rp.p[2], 0.0, 0.6, "yaw rate P"),
        _real("MC_YAWRATE_I", rp.i[2], 0.0, 10.0, "yaw rate I"),
        _real("MC_YAWRATE_D", rp.d[2], 0.0, 0.01, "yaw rate D"),
        # ours
        _real("SIM_ARM_TILT", 30.0, 0.0, 180.0, "largest tilt that allows arming (deg)"),
        _int("SYS_FAILURE_EN", 0, 0, 1, "failure injection by MAV_CMD_INJECT_FAILURE: 0 off, 1 on (PX4)"),
        _real("SIM_VEH_MASS", airframe.mass, 0.0, 1e3, "vehicle mass (kg)", read_only=True),
        _int("SIM_LS_DELAY", 0, 0, 1000, "lockstep: set-points take effect this many ticks late"),
        # control allocation geometry (PX4 CA_ROTOR*), describing the simulated frame
        _int("CA_ROTOR_COUNT", airframe.n_rotors, 0, 12, "number of rotors", read_only=True),
    ]
    for i, rotor in enumerate(airframe.rotors):
        px, py, pz = rotor.position
        specs += [
            _real(f"CA_ROTOR{i}_PX", px, -100, 100, f"rotor {i} x (m, FRD)", read_only=True),
            _real(f"CA_ROTOR{i}_PY", py, -100, 100, f"rotor {i} y (m, FRD)", read_only=True),
            _real(f"CA_ROTOR{i}_PZ", pz, -100, 100, f"rotor {i} z (m, FRD)", read_only=True),
            _real(f"CA_ROTOR{i}_CT", rotor.ct, 0, 1e4, f"rotor {i} full thrust (N)", read_only=True),
            _real(f"CA_ROTOR{i}_KM", rotor.km, -1, 1, f"rotor {i} moment coefficient (m)", read_only=True),
        ]
    return specs


def default_table(airframe: Airframe, sysid: int, airmode: int = 0) -> ParamTable:
    """A :class:`ParamTable` holding :func:`default_specs`."""
    return ParamTable(default_specs(airframe, sysid, airmode))
