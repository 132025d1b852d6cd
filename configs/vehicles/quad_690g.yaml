# The paper's experimental quadcopter (section V.B): a 3-inch Diatone Taycan
# cinewhoop, 690 g with a Pixracer, flown in a mocap lab.
version: 1
name: quad_690g
mass_kg: 0.69              # kg, all-up mass
thrust:
  model: linear            # throttle = hover_throttle * tau / g
  hover_throttle: 0.35     # normalised throttle that holds hover (PX4: MPC_THR_HOVER); or "auto"
  min_throttle: 0.05       # never send less (motors keep spinning)
  max_throttle: 0.95       # never send more (headroom for attitude control)
max_body_rate_rad_s: [4.0, 4.0, 2.0]   # rad/s about body x, y, z
feasibility_margin: 0.8    # refuse references needing more than 80 % of a limit
