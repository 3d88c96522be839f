"""MAVLink pieces both programs share: :mod:`~geopid.mavlink.signing` (MAVLink 2 signing),
:mod:`~geopid.mavlink.wire` (the fast decoder for the messages sent every tick) and
:mod:`~geopid.mavlink.px4_modes` (PX4's custom-mode numbers and names, which MAVLink does not define).

MAVLink's own numbers (message ids, ``MAV_CMD``, ``MAV_RESULT``, enums) are pymavlink's
(``pymavlink.dialects.v20.common``) everywhere; none is typed again."""
