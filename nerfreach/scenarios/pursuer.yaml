# Pursuer: an adversarial agent chases the robot within its bounds (issue 24).
#
# The agent (a 0.3 m box, up to 1 m/s^2 and 0.8 m/s) pursues the robot inside its zone Z, a
# 4 m x 2.1 m box beside the route: inflated by the agent and the robot body it comes within
# 0.1 m of the route's line, so the robot passes it on the far side while the agent presses against Z's
# edge. (Without Z the guarantee would be passive safety only: in a bounded arena a
# pursuer at least as fast as the robot's fallback can reach the robot at rest.)
name: pursuer
seed: 0
arena:
  lower: [-0.5, -3.0, -1.0]
  upper: [8.5, 3.0, 1.0]
start:
  position: [0.5, 0.0, 0.0]
goal:
  kind: point
  position: [7.5, 0.0, 0.0]
  tolerance: 0.25
body:
  kind: box
  size: [0.3, 0.3, 0.3]
agents:
  - shape: {kind: box, size: [0.3, 0.3, 0.3]}
    start: {position: [4.0, 2.0, 0.0]}
    controller: adversarial
    max_acceleration: 1.0
    max_speed: 0.8
    confinement: {lower: [2.0, 0.4, -0.5], upper: [6.0, 2.5, 0.5]}
random_obstacles:
  count: 0
dynamics: {max_acceleration: 2.0, max_speed: 2.0, actuation_error: 0.05,
           estimation_error_position: 0.01, estimation_error_velocity: 0.01}
mpc:
  mode: facets
  horizon: 20
  control_period_s: 0.1
duration_s: 20.0
goal_tolerance_m: 0.05
