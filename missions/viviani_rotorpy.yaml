# The Viviani curve of viviani.yaml (Table 1, alpha = 0.01, beta = inf) flown in
# SITL on RotorPy's Multirotor instead of gameflight's own plant: a simulator
# this project did not write, driven by collective thrust and body rates
# (cmd_ctbr), with its aerodynamics (parasitic and rotor drag, translational
# lift) in a constant 3 m/s wind. Needs the optional extra:
#   pip install 'gameflight[rotorpy]'
# See gameflight/sim/rotorpy_plant.py for the parameters and the inner rate gain. The game flies with fly's
# disturbance observer (sitl.disturbance_observer unset: on for a plant that is not the model), which removes
# the wind's push (0.97 cm over [6, 14] s; 23.6 cm with --no-disturbance-observer; docs/robustness.md).
version: 1
name: viviani_rotorpy
description: Table 1 Viviani curve on RotorPy's Multirotor, aero on, 3 m/s wind along +x
reference:
  kind: viviani
  a: 1.0
  z0: 1.5
  period_s: 16.0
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
  plant:
    kind: rotorpy          # or simply `plant: rotorpy` (aero on, no wind)
    aero: true             # RotorPy's drag, rotor drag, inflow, translational lift
    wind_m_s: [3.0, 0.0, 0.0]
    rate_time_constant_s: 0.03   # inner rate loop: RotorPy's k_w = 1 / 0.03 s
    physics_rate_hz: 1000        # RotorPy steps of 1 ms, the command held over each 5 ms period
