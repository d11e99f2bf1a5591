# Swarm: 10 agents along the route, each confined to its own cell (issue 24).
#
# Two rows of five 0.6 m cells flank the route at y = ±0.95; each agent (a 0.2 m box) moves
# inside its cell. Inflated by the agent and the robot body the cells leave a free channel
# about 0.8 m wide along the route, so there is always a way through.
name: swarm
seed: 0
arena:
  lower: [-0.5, -2.5, -1.0]
  upper: [8.5, 2.5, 1.0]
start:
  position: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [8.0, 0.0, 0.0]
  tolerance: 0.25
body:
  kind: box
  size: [0.2, 0.2, 0.2]
agents:
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [1.5, 0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [1.20, 0.65, -0.3], upper: [1.80, 1.25, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [2.75, 0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [2.45, 0.65, -0.3], upper: [3.05, 1.25, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [4.0, 0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [3.70, 0.65, -0.3], upper: [4.30, 1.25, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [5.25, 0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [4.95, 0.65, -0.3], upper: [5.55, 1.25, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [6.5, 0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [6.20, 0.65, -0.3], upper: [6.80, 1.25, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [1.5, -0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [1.20, -1.25, -0.3], upper: [1.80, -0.65, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [2.75, -0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [2.45, -1.25, -0.3], upper: [3.05, -0.65, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [4.0, -0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [3.70, -1.25, -0.3], upper: [4.30, -0.65, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [5.25, -0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [4.95, -1.25, -0.3], upper: [5.55, -0.65, 0.3]}
  - shape: {kind: box, size: [0.2, 0.2, 0.2]}
    start: {position: [6.5, -0.95, 0.0]}
    controller: random
    max_acceleration: 1.0
    max_speed: 1.0
    confinement: {lower: [6.20, -1.25, -0.3], upper: [6.80, -0.65, 0.3]}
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
