# A minimum-snap course through timed waypoints in a mocap lab (about 4 x 3 x 2 m),
# starting and ending at rest, with a terminal hold so the gains stay up at the end.
version: 1
name: waypoints
description: minimum-snap course through six timed waypoints, yaw turning through 180 deg
reference:
  kind: waypoints
  waypoints:
    - {t: 0.0,  position: [0.0, 0.0, 1.0]}
    - {t: 3.0,  position: [1.5, 0.0, 1.5]}
    - {t: 6.0,  position: [1.5, 1.5, 1.2]}
    - {t: 9.0,  position: [0.0, 1.5, 1.8]}
    - {t: 12.0, position: [-1.0, 0.5, 1.2]}
    - {t: 15.0, position: [0.0, 0.0, 1.0]}
yaw:
  kind: given             # a spline through yaw set-points (deg), at rest at both ends
  times_s: [0.0, 6.0, 12.0, 15.0]
  yaw_deg: [0.0, 90.0, 180.0, 180.0]
terminal_hold_s: 2.0
game:
  alpha: 0.005
  beta: 0.05
rate_hz: 200
vehicle: ../configs/vehicles/quad_690g.yaml
sitl:
  initial_state:
    position: [0.0, 0.0, 1.0]
