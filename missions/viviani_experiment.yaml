# The paper's experiment (section V.B): the Viviani curve with a = 0.75, yaw 0,
# flown at 200 Hz with small alpha and beta on a 690 g quadcopter. A 3 s terminal
# hold keeps the gains alive at the end of the curve (P(t_f) = 0 otherwise makes
# the last second nearly open loop).
version: 1
name: viviani_experiment
description: Section V.B experiment, Viviani curve a = 0.75, alpha = 0.0005, beta = 0.001, 3 s terminal hold
reference:
  kind: viviani
  a: 0.75
  z0: 1.5
  period_s: 16.0
yaw:
  kind: constant
  yaw_deg: 0.0
game:
  alpha: 0.0005
  beta: 0.001
rate_hz: 200
terminal_hold_s: 3.0
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0]
    quaternion: [1.0, 0.0, 0.0, 0.0]
  # section V.B in simulation: rotor drag, and the controller sees a mocap-like pose
  # (240 Hz, 0.2 mm / 0.2 mrad noise: "sub-millimetre", 5 ms latency) with velocity
  # from a Savitzky-Golay filter (docs/paper-reproduction.md shows the noise sensitivity)
  disturbance:
    drag: {d_per_s: [0.544, 0.386, 0.0]}
  sensors:
    pose_noise_m: 0.0002
    attitude_noise_rad: 0.0002
    latency_s: 0.005
    velocity_from_pose: true
    mocap_rate_hz: 240
    savgol_window: 9
    savgol_polyorder: 2
  # scored as in docs/paper-reproduction.md (the experiment converges at about 4 s): [4 s, 2 s before the end]
  metrics:
    window_s: [4.0, null]
