# Patrol: a quadrotor patrols a zone that the route passes through (issue 24).
#
# The agent is the built-in procedural quadrotor's hull (no NeRF hull is packaged; a scene
# may name one with kind: hull). Its zone Z is a 0.3 m slab across the route, 4 m wide
# and 1.2 m tall; it patrols four waypoints in turn. The robot rests beside the zone and
# crosses behind the agent.
name: patrol
seed: 0
arena:
  lower: [-0.5, -3.0, -1.5]
  upper: [6.5, 3.0, 1.5]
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
  - shape: {kind: builtin, name: quadrotor}
    start: {position: [3.0, 1.5, 0.4], velocity: [0.0, 0.0, 0.0]}
    controller: patrol
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [2.85, -2.0, -0.6], upper: [3.15, 2.0, 0.6]}
    waypoints: [[3.0, 1.7, 0.4], [3.0, -1.7, 0.4], [3.0, -1.7, -0.4], [3.0, 1.7, -0.4]]
random_obstacles:
  count: 0
dynamics: {max_acceleration: 2.0, max_speed: 2.0, actuation_error: 0.05,
           estimation_error_position: 0.01, estimation_error_velocity: 0.01}
mpc:
  mode: facets
  horizon: 20
  control_period_s: 0.1
duration_s: 25.0
goal_tolerance_m: 0.05
