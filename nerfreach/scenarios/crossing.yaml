# Crossing: an agent patrols a lane across the route, back and forth (issue 24).
#
# The lane Z is 0.2 m deep along the route and 6 m long across it; the agent (a 0.3 m box)
# patrols its length at up to 1 m/s. Every plan must end at rest outside Z inflated by the
# agent's shape and the robot body, so the robot waits beside the lane and crosses when the
# agent's reachable sets leave the route free for long enough.
name: crossing
seed: 0
arena:
  lower: [-0.5, -3.5, -1.0]
  upper: [6.5, 3.5, 1.0]
start:
  position: [0.5, 0.0, 0.0]
goal:
  kind: point
  position: [5.5, 0.0, 0.0]
  tolerance: 0.25
body:
  kind: builtin
  name: quadrotor
agents:
  - shape: {kind: box, size: [0.3, 0.3, 0.3]}
    start: {position: [3.0, 2.0, 0.0], velocity: [0.0, -1.0, 0.0]}
    controller: patrol
    max_acceleration: 1.0
    max_speed: 1.0
    measurement_error_position: 0.02
    measurement_error_velocity: 0.05
    confinement: {lower: [2.9, -3.0, -0.1], upper: [3.1, 3.0, 0.1]}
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
