"""The ``fly`` session: flying a gain schedule on a PX4 autopilot over MAVLink offboard.

- :mod:`~gameflight.config.fly`: ``FlyConfig``, the mission's ``fly:`` section.
- :mod:`gameflight.pose`: pose sources (MAVLink telemetry, the UDP pose packet, motion capture).
- :mod:`~gameflight.flight.failsafe`: end reasons, setpoint shaping and the NaN guard, the failsafe monitor.
- :mod:`~gameflight.flight.session`: the flight's state machine (no I/O) and the real-time loop.
- :mod:`~gameflight.flight.autopilot`: the pymavlink link the loop drives; set-up requests.
- :mod:`~gameflight.flight.mavsdk_backend`: the same link over MAVSDK 4.x.
- :mod:`~gameflight.flight.dashboard`: the live Rich table.
- :mod:`~gameflight.flight.command`: ``gameflight fly`` (the only module here that prints).

See docs/flying.md and docs/pose-feed.md.
"""
