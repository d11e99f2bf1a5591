# S1 (the paper's first scenario, Fig. 7): the robot's own geometry as the body.
#
# The paper's arena is a cube of side 8 m with the start at the corner (0, 0, 0). A robot
# body of ~0.5 m centred at that corner would stick out of the cube, so the arena here is
# the 8 m cube enlarged by 0.5 m (more than the body's half-size) on every side:
# [-0.5, 8.5]^3. The start (0, 0, 0) and the goal (7.5, 7.5, 7.5) are the paper's.
name: s1
seed: 0
arena:
  lower: [-0.5, -0.5, -0.5]
  upper: [8.5, 8.5, 8.5]
start:
  position: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
# The goal point, as a small cube of half-width `tolerance`.
goal:
  kind: point
  position: [7.5, 7.5, 7.5]
  tolerance: 0.25
# The robot body: the built-in procedural quadrotor's convex hull. The demo substitutes the
# NeRF-extracted hull (kind: hull, path: .../hull.json).
body:
  kind: builtin
  name: quadrotor
obstacles: []
# The paper says 8 cuboids in one place and 6 in another; the count is a parameter and S1
# uses 8. Sizes up to 2.5 m leave room for a path for every seed 0-19.
random_obstacles:
  count: 8
  min_size: [0.5, 0.5, 0.5]
  max_size: [2.5, 2.5, 2.5]
  clearance: 0.5
  max_tries: 1000
# Double integrator limits (per axis) and the uncertainty boxes W and E0.
dynamics:
  max_acceleration: 2.0
  max_speed: 2.0
  actuation_error: 0.05
  estimation_error_position: 0.01
  estimation_error_velocity: 0.01
# The paper's form of the MPC: one separating facet per obstacle and step (DESIGN §6).
mpc:
  mode: facets
  horizon: 20
  control_period_s: 0.1
  goal_weight: 10.0
  running_goal_weight: 0.1
  input_weight: 0.05
duration_s: 30.0
goal_tolerance_m: 0.05
# The reachable set R(T) is shown at T = 0.5 s, as in the paper.
reach_lookahead_s: 0.5
