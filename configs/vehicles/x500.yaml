# A PX4 x500-class quadcopter (about 2 kg), as in PX4's Gazebo SITL.
version: 1
name: x500
mass_kg: 2.0               # kg
thrust:
  model: linear            # throttle = hover_throttle * tau / g
  hover_throttle: auto     # read MPC_THR_HOVER from the autopilot at fly time
  assumed_hover_throttle: 0.6   # used for planning and SITL until an autopilot answers
  min_throttle: 0.08
  max_throttle: 0.95
max_body_rate_rad_s: [3.0, 3.0, 1.5]   # rad/s about body x, y, z
feasibility_margin: 0.8
