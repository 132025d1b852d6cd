# The Viviani curve of missions/viviani.yaml for a real PX4 (beyond the paper, issue 9):
# the game with integral action (it removes a steady thrust or wind offset) and a model
# of the autopilot's rate loop (the vehicle file's rate_loop, by default PX4's autotune
# target: 64/64/91 ms), which feeds back the measured body rates. The SITL plant lags the
# body rates by 40 ms, so `gameflight sitl` flies a vehicle that is not the game's model.
# (missions/viviani.yaml stays the paper's game; docs/planning.md "Extensions".)
version: 1
name: viviani_px4
description: Table 1 Viviani curve, alpha = 0.01, beta = inf, with integral action and the rate-loop lag model
reference:
  kind: viviani
  a: 1.0            # m
  z0: 1.5           # m
  period_s: 16.0    # s
yaw:
  kind: constant
  yaw_deg: 0.0
game:
  alpha: 0.01
  beta: .inf
  integral: {weight: 1.0, limit_m_s: 2.0}   # w_xi on the integral of the position error; |xi| clamp, m s
  rate_lag: true                            # the vehicle's rate_loop as a first-order lag
rate_hz: 200
terminal_hold_s: 0
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0]
    quaternion: [1.0, 0.0, 0.0, 0.0]
  plant:
    rate_time_constant_s: 0.04   # s: the simulated autopilot's body rates lag the setpoints
