# The paper's simulation, case 1 (section V.A.1): the Viviani curve of Table 1
# with a = 1 and yaw 0, no disturbance, beta -> inf (the LQR case), alpha = 0.01.
# The vehicle starts at rest at the origin: an initial error of 2.5 m.
version: 1
name: viviani
description: Table 1 Viviani curve, a = 1, alpha = 0.01, beta = inf, no disturbance
reference:
  kind: viviani
  a: 1.0            # m
  z0: 1.5           # m, height of the double point
  period_s: 16.0    # s for the whole curve (x, y repeat every 8 s)
yaw:
  kind: constant
  yaw_deg: 0.0
game:
  alpha: 0.01       # control penalty (lower: tighter tracking, more effort)
  beta: .inf        # disturbance penalty (inf: LQR)
rate_hz: 200        # schedule and controller rate (the paper's experiment: 200 Hz)
terminal_hold_s: 0  # the paper flies exactly t_f = 16 s
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0]
    quaternion: [1.0, 0.0, 0.0, 0.0]
