"""PX4 custom modes (geopid.mavlink.px4_modes): the encoding of px4_custom_mode.h and the names the programs print."""

from __future__ import annotations

import pytest

from geopid.mavlink import px4_modes as P


def test_numbers_are_px4s() -> None:
    # src/modules/commander/px4_custom_mode.h (PX4_CUSTOM_MAIN_MODE_*, PX4_CUSTOM_SUB_MODE_AUTO_*)
    assert (P.MAIN_MANUAL, P.MAIN_ALTCTL, P.MAIN_POSCTL, P.MAIN_AUTO) == (1, 2, 3, 4)
    assert (P.MAIN_ACRO, P.MAIN_OFFBOARD, P.MAIN_STABILIZED, P.MAIN_RATTITUDE) == (5, 6, 7, 8)
    assert (P.SUB_AUTO_READY, P.SUB_AUTO_TAKEOFF, P.SUB_AUTO_LOITER, P.SUB_AUTO_MISSION) == (1, 2, 3, 4)
    assert (P.SUB_AUTO_RTL, P.SUB_AUTO_LAND, P.SUB_AUTO_RTGS) == (5, 6, 7)
    assert (P.SUB_AUTO_FOLLOW_TARGET, P.SUB_AUTO_PRECLAND) == (8, 9)


@pytest.mark.parametrize("main", range(256))
def test_encode_decode_round_trip(main: int) -> None:
    for sub in (0, 1, 6, 9, 255):
        c = P.encode_custom_mode(main, sub)
        assert c == (main << 16) | (sub << 24)
        assert P.decode_custom_mode(c) == (main, sub) and P.main_mode(c) == main


def test_names() -> None:
    assert P.mode_name(P.encode_custom_mode(P.MAIN_OFFBOARD)) == "OFFBOARD"
    assert P.mode_name(P.encode_custom_mode(P.MAIN_AUTO, P.SUB_AUTO_LAND)) == "AUTO.LAND"
    assert P.mode_name(P.encode_custom_mode(P.MAIN_AUTO, P.SUB_AUTO_FOLLOW_TARGET)) == "AUTO.FOLLOW"
    assert P.mode_name(P.encode_custom_mode(P.MAIN_AUTO, 42)) == "AUTO.42"
    assert P.mode_name(P.encode_custom_mode(9)) == "MODE9"
    assert P.mode_name(P.encode_custom_mode(P.MAIN_POSCTL, 5)) == "POSCTL"  # a sub mode only means something in AUTO
