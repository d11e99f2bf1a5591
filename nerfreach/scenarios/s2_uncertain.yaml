# S2 with four times the paper's actuation and estimation errors: the scene of the no-tube
# ablation (nerfreach/campaigns/ablation.yaml). A hold that large errors cannot saturate
# needs a softer stiffness (mpc.hold_stiffness), else the scenario is refused.
#
# Same arena as S1 (the 8 m cube enlarged by 0.5 m on every side, so that the body fits at
# the start corner), 10 random cuboids, and a small robot: a 0.2 m cube, nearly a point.
name: s2_uncertain
seed: 0
arena:
  lower: [-0.5, -0.5, -0.5]
  upper: [8.5, 8.5, 8.5]
start:
  position: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
# The goal set: the built-in quadrotor's convex hull placed at (7.5, 7.5, 7.5). The demo
# substitutes the NeRF-extracted hull (kind: hull, path: .../hull.json).
goal:
  kind: builtin
  name: quadrotor
  position: [7.5, 7.5, 7.5]
body:
  kind: box
  size: [0.2, 0.2, 0.2]
obstacles: []
random_obstacles:
  count: 10
  min_size: [0.5, 0.5, 0.5]
  max_size: [2.5, 2.5, 2.5]
  clearance: 0.5
  max_tries: 1000
# Double integrator limits (per axis) and the uncertainty boxes W and E0.
dynamics:
  max_acceleration: 2.0
  max_speed: 2.0
  actuation_error: 0.2
  estimation_error_position: 0.04
  estimation_error_velocity: 0.04
# The paper's form of the MPC: one separating facet per obstacle and step (DESIGN §6).
mpc:
  mode: facets
  hold_stiffness: 1.0
  horizon: 20
  control_period_s: 0.1
  goal_weight: 10.0
  running_goal_weight: 0.1
  input_weight: 0.05
duration_s: 30.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
