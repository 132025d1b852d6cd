"""The simulated autopilot: the SITL plant behind MAVLink 2, answering as a real autopilot does.

``gameflight sitl MISSION --mavlink URL`` serves it (through
:mod:`gameflight.services.serve`). Modules, one responsibility each:

- :mod:`~gameflight.vehicle_sim.dialect`: what differs between autopilots (the
  :class:`~gameflight.vehicle_sim.dialect.SimDialect` protocol: mode encoding
  and names, the parameters, what OFFBOARD/GUIDED acceptance means, how a
  SET_ATTITUDE_TARGET is read); :mod:`~gameflight.vehicle_sim.px4` implements PX4;
- :mod:`~gameflight.vehicle_sim.protocol`: the autopilot's protocol state
  machine (modes, arming, commands and ACKs, parameters, message intervals,
  the setpoint-stream watchdog), pure: driven by ``handle(msg, now)`` and ``update(now)``;
- :mod:`~gameflight.vehicle_sim.onboard`: the vehicle's own Hold/Land
  position controller and attitude controller;
- :mod:`~gameflight.vehicle_sim.telemetry`: encoding of HEARTBEAT,
  ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY ... (frames only through
  :mod:`gameflight.frames`);
- :mod:`~gameflight.vehicle_sim.physics`: the plant of :mod:`gameflight.sim`
  with ground contact, built from a mission;
- :mod:`~gameflight.vehicle_sim.vehicle`: :class:`SimulatedVehicle`, the
  pieces put together on a clock (no sockets: tests drive it directly);
- :mod:`~gameflight.vehicle_sim.serve`: the real-time socket loop (no
  printing; events through an ``on_event(t, text)`` callback).

Inside, everything is in the paper's frames (ENU world, FLU body, specific
thrust in m/s^2); NED/FRD exists only in the messages. What is modelled,
and what is not: ``docs/simulated-vehicle.md``.
"""
