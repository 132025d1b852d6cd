# missions/viviani.yaml flown against a vehicle that is not its file (issue 9, condition A, thrust part):
# the true hover throttle is 0.5 (the vehicle file quad_690g says 0.35), MPC_THR_HOVER reports a stale 0.42
# (used only where a vehicle file says hover_throttle: auto), the battery sags 0.004 per second, and the
# autopilot's rate loop lags 40 ms. The in-process sitl flies the throttle path of fly with the hover-throttle
# estimator of fly.hover_estimator and the disturbance observer of fly.disturbance_observer (both on, as in fly);
# --no-hover-estimator flies the file's 0.35, --no-disturbance-observer the paper's nominal (docs/robustness.md).
version: 1
name: viviani_thrust
description: Viviani curve on a vehicle with a wrong thrust map, battery sag and a 40 ms rate-loop lag
reference:
  kind: viviani
  a: 1.0            # m
  z0: 1.5           # m, height of the double point
  period_s: 16.0    # s
yaw:
  kind: constant
  yaw_deg: 0.0
game:
  alpha: 0.01
  beta: .inf
rate_hz: 200
terminal_hold_s: 0
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0]
    quaternion: [1.0, 0.0, 0.0, 0.0]
  plant: {rate_time_constant_s: 0.04}      # s, first-order lag of the body rates
  vehicle_truth:
    hover_throttle: 0.5                     # the vehicle's true hover throttle
    reported_hover_throttle: 0.42           # what MPC_THR_HOVER says (stale)
    hover_sag_per_s: 0.004                  # battery sag, 1/s after the start (sitl --mavlink: after arming)
fly:
  # the band of the in-flight estimate about the file's 0.35: +-0.3, not the default 0.25. The true hover throttle
  # is 0.5 and sags 0.004/s from arming: with the entry from the ground (9.2 s) a flight plus its calm end lasts
  # 27 s, and 0.5 + 0.004 * 27 = 0.61 leaves [0.10, 0.60] (the failsafe would rightly end it in Hold)
  hover_estimator: {thr_range: 0.3}
