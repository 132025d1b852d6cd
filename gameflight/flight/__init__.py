"""The ``fly`` session: flying a gain schedule on an autopilot over MAVLink offboard.

- :mod:`~gameflight.flight.failsafe`: end reasons, setpoint shaping and the NaN guard, the failsafe monitor.
- :mod:`~gameflight.flight.session`: the flight's state machine (no I/O; the autopilot's modes and
  commands come from its dialect, :mod:`gameflight.link.dialect`) and the real-time loop.
- :mod:`~gameflight.flight.autopilot`: the pymavlink link the loop drives; set-up requests.
- :mod:`~gameflight.flight.mavsdk_backend`: the same link over MAVSDK 4.x.

The assembly of a flight over either link is :mod:`gameflight.services.fly`; the command,
its messages and the live dashboard are in :mod:`gameflight.cli` (``fly``, ``fly_render``,
``fly_dashboard``). Nothing here prints. See docs/flying.md and docs/pose-feed.md.
"""
