"""MAVLink pieces both programs share: :mod:`~geopid.mavlink.signing` (MAVLink 2 signing) and
:mod:`~geopid.mavlink.wire` (the fast decoder for the messages sent every tick)."""
