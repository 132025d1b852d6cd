# The paper's simulation, case 2 (section V.A.2): the same Viviani curve with
# rotor drag (Faessler, Franchi, Scaramuzza 2018) and a constant body-rate
# disturbance of 10 % of the peak nominal rates; alpha = 0.0005, beta = 0.001.
version: 1
name: viviani_drag
description: Table 1 Viviani curve under rotor drag and a 10 % body-rate bias, alpha = 0.0005, beta = 0.001
reference:
  kind: viviani
  a: 1.0
  z0: 1.5
  period_s: 16.0
yaw:
  kind: constant
  yaw_deg: 0.0
game:
  alpha: 0.0005
  beta: 0.001
rate_hz: 200
terminal_hold_s: 0
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0]
    quaternion: [1.0, 0.0, 0.0, 0.0]
  # section V.A.2: rotor drag a = -R D R^T v (Faessler et al. 2018, rpg fpv values)
  # plus a constant body-rate bias of 10 % of each axis's peak nominal |w*|
  disturbance:
    drag: {d_per_s: [0.544, 0.386, 0.0]}   # 1/s about body x, y, z
    body_rate_bias: {fraction_of_peak: 0.1}
