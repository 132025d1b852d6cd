# The paper's Viviani mission (missions/viviani.yaml) flown in 1000 plausible worlds by the paper's game, its
# robust variants (issue 9) and the two baselines: which fraction of worlds does each fly within 5 cm over
# [6, 14] s, and what breaks it? docs/campaigns.md has the figures and what each quantity sets.
#
#   gameflight campaign campaigns/viviani_uncertain.yaml                 # 1000 worlds x 7 controllers
#   gameflight campaign campaigns/viviani_uncertain.yaml --flights 100   # the same first 100 worlds
version: 1
name: viviani_uncertain
description: Viviani (Table 1) over 1000 uncertain worlds; the game, its robust variants and two baselines
missions:
  - ../missions/viviani.yaml
controllers:
  - game            # the paper's game as planned (alpha 0.01, beta inf), hover throttle from the vehicle file
  - game_hover      # + the in-flight hover-throttle estimate
  - game_integral   # + integral action
  - game_lag        # + the rate-loop-lag model
  - game_all        # all three
  - geometric       # Lee et al. 2010
  - cascade         # PX4-style cascade
flights: 1000       # worlds; each is flown by every controller
seed: 2026          # world i is drawn from (seed, i) alone
batch_size: 25      # flights per task (the rows do not depend on it)
outcome:
  tracked_max_error_m: 0.05   # tracked: converged, max error over the window at most 5 cm
  diverged_error_m: 1.5       # diverged: still farther than this at the end
uncertain:
  # the vehicle file says hover throttle 0.35: the true one is 0.35 (1 + e) (1 + m)
  hover_throttle_error: {kind: normal, mean: 0.0, std: 0.1, low: -0.3, high: 0.3}   # thrust-map error, fraction
  mass_error: {kind: uniform, low: -0.05, high: 0.10}                                # payload, fraction
  hover_sag_per_s: {kind: uniform, low: 0.0, high: 0.004}                            # battery sag, 1/s
  rate_time_constant_s: {kind: log_uniform, low: 0.01, high: 0.08}                   # autopilot rate loop, s
  drag_xy_per_s: {kind: uniform, low: 0.0, high: 0.6}                                # rotor drag, 1/s
  drag_z_per_s: {kind: uniform, low: 0.0, high: 0.3}
  wind_speed_m_s: {kind: uniform, low: 0.0, high: 3.0}                               # horizontal wind, m/s
  wind_direction_deg: {kind: uniform, low: 0.0, high: 360.0}
  gust_rms_m_s: {kind: uniform, low: 0.0, high: 0.5}                                 # gusts, m/s RMS per axis
  pose_noise_m: {kind: log_uniform, low: 0.0002, high: 0.002}                        # mocap noise, m
  attitude_noise_rad: {kind: log_uniform, low: 0.0005, high: 0.005}                  # rad
  latency_s: {kind: choice, values: [0.0, 0.005, 0.01, 0.02]}                        # pose age, s
  initial_position_error_m: {kind: uniform, low: 0.0, high: 0.5}                     # m, on top of the start
  initial_attitude_error_deg: {kind: uniform, low: 0.0, high: 10.0}                  # deg
