# A climbing helix: two turns of radius 1 m in 12 s, climbing 0.1 m/s, yaw fixed north.
version: 1
name: helix
description: two turns of a 1 m helix climbing at 0.1 m/s, yaw 90 deg (north in ENU)
reference:
  kind: circle
  center: [0.0, 0.0, 1.0]
  radius_m: 1.0
  period_s: 6.0
  climb_rate_m_s: 0.1
horizon_s: 12.0           # two periods
yaw:
  kind: constant
  yaw_deg: 90.0
terminal_hold_s: 2.0
game:
  alpha: 0.002
  beta: 0.01
rate_hz: 200
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [1.0, 0.0, 1.0]
    quaternion: [0.7071067811865476, 0.0, 0.0, 0.7071067811865476]
