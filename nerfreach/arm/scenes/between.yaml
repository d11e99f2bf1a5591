# Pass between two NeRF objects.
#
# The built-in crate's hull stands on the floor and the quadrotor's hull hangs above it, both
# 0.55 m in front of the arm; the hand sweeps from the left to the right through the gap
# between them, pointing forward.
name: between
seed: 0
start: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
goals:
  - [-0.804, -1.314, 1.292, -2.504, -0.243, 3.31, 0.785]   # hand left of the gap
  - [-2.15, -1.314, 1.292, -2.504, -0.243, 3.31, 0.785]    # joint 1 swept: right of it
obstacles:
  - {kind: box, size: [2.0, 2.0, 0.05], position: [0.0, 0.0, -0.025]}   # floor
  - {kind: builtin, name: crate, position: [0.72, 0.0, 0.15]}
  - {kind: builtin, name: quadrotor, position: [0.72, 0.0, 0.70]}
