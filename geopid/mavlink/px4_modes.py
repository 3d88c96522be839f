"""PX4 custom flight modes: the one table of their numbers and names, and the ``custom_mode`` encoding.

PX4 ``src/modules/commander/px4_custom_mode.h``: ``union px4_custom_mode`` is
``reserved:16, main_mode:8, sub_mode:8``, so on the wire (HEARTBEAT ``custom_mode``,
``MAV_CMD_DO_SET_MODE`` param2/param3 as main/sub) ``custom_mode = main << 16 | sub << 24``.
The sub mode means something only under ``AUTO`` (``PX4_CUSTOM_SUB_MODE_AUTO_*``).

These numbers are PX4's, not MAVLink's (pymavlink has none of them), which is why
they live here; the companion and the bundled vehicle both read them from this module.
"""

from __future__ import annotations

# px4_custom_mode.h: enum PX4_CUSTOM_MAIN_MODE
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
MAIN_RATTITUDE = 8

# px4_custom_mode.h: enum PX4_CUSTOM_SUB_MODE_AUTO (7 was RTGS, now PX4_CUSTOM_SUB_MODE_AUTO_RESERVED_DO_NOT_USE)
SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6
SUB_AUTO_RTGS = 7
SUB_AUTO_FOLLOW_TARGET = 8
SUB_AUTO_PRECLAND = 9

MAIN_MODE_NAMES: dict[int, str] = {
    MAIN_MANUAL: "MANUAL",
    MAIN_ALTCTL: "ALTCTL",
    MAIN_POSCTL: "POSCTL",
    MAIN_AUTO: "AUTO",
    MAIN_ACRO: "ACRO",
    MAIN_OFFBOARD: "OFFBOARD",
    MAIN_STABILIZED: "STABILIZED",
    MAIN_RATTITUDE: "RATTITUDE",
}
AUTO_SUB_MODE_NAMES: dict[int, str] = {
    SUB_AUTO_READY: "READY",
    SUB_AUTO_TAKEOFF: "TAKEOFF",
    SUB_AUTO_LOITER: "LOITER",
    SUB_AUTO_MISSION: "MISSION",
    SUB_AUTO_RTL: "RTL",
    SUB_AUTO_LAND: "LAND",
    SUB_AUTO_RTGS: "RTGS",
    SUB_AUTO_FOLLOW_TARGET: "FOLLOW",
    SUB_AUTO_PRECLAND: "PRECLAND",
}


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT ``custom_mode`` of PX4 main mode ``main`` and sub mode ``sub``: ``main << 16 | sub << 24``."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``(main, sub)`` of a HEARTBEAT ``custom_mode`` (inverse of :func:`encode_custom_mode`)."""
    c = int(custom_mode)
    return (c >> 16) & 0xFF, (c >> 24) & 0xFF


def main_mode(custom_mode: int) -> int:
    """The PX4 main mode of a HEARTBEAT ``custom_mode``."""
    return (int(custom_mode) >> 16) & 0xFF


def mode_name(custom_mode: int) -> str:
    """PX4 flight mode of a HEARTBEAT ``custom_mode``: ``OFFBOARD``, ``AUTO.LAND``; ``MODE9``, ``AUTO.12`` if unknown."""
    main, sub = decode_custom_mode(custom_mode)
    name = MAIN_MODE_NAMES.get(main, f"MODE{main}")
    if main == MAIN_AUTO:
        name += "." + AUTO_SUB_MODE_NAMES.get(sub, str(sub))
    return name
