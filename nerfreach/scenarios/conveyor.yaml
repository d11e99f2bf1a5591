# Conveyor: boxes on a belt across the route (issue 24).
#
# Three 0.3 m boxes ride a belt along y at 0.5 m/s (constant velocity; the belt's end stops
# them). The planner assumes only their bounds: up to 0.3 m/s^2 and 0.6 m/s, on the belt.
# The robot waits beside the belt and crosses in a gap between boxes.
name: conveyor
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
  kind: box
  size: [0.3, 0.3, 0.3]
agents:
  - shape: {kind: box, size: [0.3, 0.3, 0.3]}
    start: {position: [3.0, -2.5, 0.0], velocity: [0.0, 0.5, 0.0]}
    controller: constant_velocity
    max_acceleration: 0.3
    max_speed: 0.6
    confinement: {lower: [2.95, -3.0, -0.05], upper: [3.05, 3.0, 0.05]}
  - shape: {kind: box, size: [0.3, 0.3, 0.3]}
    start: {position: [3.0, -1.0, 0.0], velocity: [0.0, 0.5, 0.0]}
    controller: constant_velocity
    max_acceleration: 0.3
    max_speed: 0.6
    confinement: {lower: [2.95, -3.0, -0.05], upper: [3.05, 3.0, 0.05]}
  - shape: {kind: box, size: [0.3, 0.3, 0.3]}
    start: {position: [3.0, 0.5, 0.0], velocity: [0.0, 0.5, 0.0]}
    controller: constant_velocity
    max_acceleration: 0.3
    max_speed: 0.6
    confinement: {lower: [2.95, -3.0, -0.05], upper: [3.05, 3.0, 0.05]}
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
