"""Pose sources for ``gameflight fly``: where the controller's p, v, q come from.

Every source returns :class:`~gameflight.pose.base.Pose` samples in the paper's
frames (world ENU, z up; body FLU; quaternion [w, x, y, z] body->world),
stamped with the ``time.monotonic()`` instant the sample was taken off the
wire. Conversions from NED/FRD go through :mod:`gameflight.frames`, nowhere else.

- :mod:`~gameflight.pose.base`: ``Pose``, ``PoseStats`` and the ``PoseSource`` interface;
- :mod:`~gameflight.pose.gate`: ``PoseGate``, the plausibility gate (docs/safety.md);
- :mod:`~gameflight.pose.mavlink`: the autopilot's own estimate, fed by the flight loop;
- :mod:`~gameflight.pose.udp`: the UDP pose packet (wire format in :mod:`gameflight.link.pose_wire`);
- :mod:`~gameflight.pose.mocap`: motion capture through the ``motioncapture`` package.

A ``fly.pose`` entry names one of them and builds it
(:mod:`gameflight.config.fly`: ``MavlinkPoseSpec``, ``UdpPoseSpec``, ``MocapPoseSpec``).
When a sample carries no velocity, the sources estimate it with
:class:`gameflight.core.estimation.SavitzkyGolayVelocity`, the estimator the
SITL sensor runs too.
"""
