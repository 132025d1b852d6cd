# A 3 x 2 m figure-eight (lemniscate of Gerono) in 14 s, yaw fixed,
# flown twice, under the paper's disturbance model in SITL.
version: 1
name: figure_eight
description: 3 x 2 m figure-eight in 14 s, twice, yaw 0, drag + rate bias in SITL
reference:
  kind: figure_eight
  center: [0.0, 0.0, 1.5]
  size_x_m: 3.0
  size_y_m: 2.0
  period_s: 14.0
horizon_s: 28.0
yaw:
  kind: constant          # yaw along the velocity would turn at ~1.6 rad/s at the lobe tips
  yaw_deg: 0.0
terminal_hold_s: 2.0
game:
  alpha: 0.001
  beta: 0.002
rate_hz: 200
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [0.0, 0.0, 1.5]
  disturbance:
    drag: {d_per_s: [0.544, 0.386, 0.0]}
    body_rate_bias: {fraction_of_peak: 0.1}
