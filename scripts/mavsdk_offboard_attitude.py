#!/usr/bin/env python3
"""Offboard attitude control with MAVSDK 4.1 (the ``mavsdk`` ctypes binding), against our vehicle or PX4.

The same job as :class:`companion.offboard.OffboardAttitudeStream`, done with
MAVSDK instead of pymavlink: connect, take off with attitude set-points (a small
altitude loop on the thrust), hover, land, wait for the disarm. MAVSDK's offboard
plugin does the streaming itself (20 Hz, ``offboard_impl.cpp``): it needs a
set-point before ``start()``, and it stops streaming silently when the heartbeat
does not show OFFBOARD after a few seconds.

API of the installed package used here (``mavsdk`` 4.x: no ``mavsdk_server``, no
asyncio needed; calls block and raise ``*Error`` on a bad result)::

    Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    .add_any_connection(url) -> ConnectionResult;  .first_autopilot(timeout_s) -> System | None
    Telemetry(system).position_velocity_ned() / .armed() / .flight_mode() / .health_all_ok()
    Offboard(system).set_attitude(Attitude(roll_deg, pitch_deg, yaw_deg, thrust_value)); .start(); .stop()
    Action(system).arm(); .land()

Usage::

    sim-bridge --instance 0 &                      # the bundled vehicle (real time)
    python scripts/mavsdk_offboard_attitude.py --url udpin://0.0.0.0:14540 --altitude 2 --hover-time 5

Exit codes: 0 flown and disarmed; 1 a refusal or timeout (the message says which);
2 a usage error; 130 interrupted. Thrust: the normalized hover thrust ``--hover-thrust``
(0.426 for the bundled paper quadrotor: m g / total rotor thrust,
``geopid.px4.thrust_mapping.hover_thrust``) plus a PD term on altitude.
"""

from __future__ import annotations

import argparse
import math
import sys
import time


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    p.add_argument("--altitude", type=float, default=2.0, help="hover height above the start (m)")
    p.add_argument("--hover-time", type=float, default=5.0, help="seconds at the hover height")
    p.add_argument("--hover-thrust", type=float, default=0.426, help="normalized hover thrust (0..1)")
    p.add_argument("--timeout", type=float, default=15.0, help="seconds to wait for the vehicle")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not 0.0 < args.hover_thrust < 1.0 or args.altitude <= 0.0 or args.hover_time < 0.0:
        print(
            "mavsdk_offboard_attitude: error: need 0 < --hover-thrust < 1, --altitude > 0, --hover-time >= 0",
            file=sys.stderr,
        )
        return 2
    try:
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk, MavsdkError
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.offboard import Attitude, Offboard
        from mavsdk.plugins.telemetry import FlightMode, Telemetry
    except ImportError as exc:
        print(f"mavsdk_offboard_attitude: error: the mavsdk 4.x package is needed ({exc})", file=sys.stderr)
        return 2

    def say(msg: str) -> None:
        print(f"mavsdk_offboard_attitude: {msg}", file=sys.stderr, flush=True)

    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        res = mav.add_any_connection(args.url)
        if res != ConnectionResult.SUCCESS:
            say(f"error: cannot open {args.url}: {res.name}")
            return 2
        system = mav.first_autopilot(timeout_s=args.timeout)
        if system is None:
            say(f"error: no autopilot on {args.url} within {args.timeout:g} s")
            return 1
        telemetry, offboard, action = Telemetry(system), Offboard(system), Action(system)
        t_wait = time.monotonic()
        while not math.isfinite(z0 := telemetry.position_velocity_ned().position.down_m):
            # MAVSDK reports NaN until the first LOCAL_POSITION_NED: never fly on it.
            if time.monotonic() - t_wait > args.timeout:
                say("error: no position telemetry (LOCAL_POSITION_NED) from the vehicle")
                return 1
            time.sleep(0.05)
        target = z0 - args.altitude

        def thrust_for(z_ref: float) -> float:
            pv = telemetry.position_velocity_ned()
            # PD on height: NED z down, so a vehicle below the target (z > z_ref) needs more thrust.
            t = args.hover_thrust + 0.08 * (pv.position.down_m - z_ref) + 0.08 * pv.velocity.down_m_s
            return min(max(t, 0.0), 1.0) if math.isfinite(t) else args.hover_thrust

        offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))  # a set-point before start(), as MAVSDK requires
        offboard.start()  # MAVSDK: stream, then DO_SET_MODE OFFBOARD
        say("offboard started")
        action.arm()
        say("armed; climbing")
        t0 = time.monotonic()
        climb_s = max(2.0, args.altitude / 0.5)
        while True:  # climb on a ramp, then hover
            el = time.monotonic() - t0
            if el > climb_s + args.hover_time:
                break
            z_ref = z0 + (target - z0) * min(1.0, el / climb_s)
            offboard.set_attitude(Attitude(0.0, 0.0, 0.0, thrust_for(z_ref)))
            if telemetry.flight_mode() != FlightMode.OFFBOARD and el > 3.0:
                say(f"error: the vehicle left OFFBOARD ({telemetry.flight_mode().name})")
                return 1
            time.sleep(0.02)
        pv = telemetry.position_velocity_ned()
        say(f"hovered at {-(pv.position.down_m - z0):.2f} m above the start (target {args.altitude:g} m)")
        offboard.stop()  # MAVSDK: stops the stream and switches to HOLD (so stop first, then land)
        action.land()  # AUTO.LAND; PX4 disarms after landing (COM_DISARM_LAND)
        t1 = time.monotonic()
        while telemetry.armed():
            if time.monotonic() - t1 > 30.0:
                say("error: still armed 30 s after the land command")
                return 1
            time.sleep(0.2)
        say("landed and disarmed")
        return 0
    except MavsdkError as exc:
        say(f"error: {exc}")
        return 1
    except KeyboardInterrupt:
        say("interrupted")
        return 130
    finally:
        mav.destroy()


if __name__ == "__main__":
    sys.exit(main())
