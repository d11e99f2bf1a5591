# Reach into a shelf past a NeRF mug.
#
# A shelf of boxes stands 0.55 m in front of the arm: a bottom board, a middle board, two
# sides and a back. The built-in mug's hull (the stand-in for its NeRF hull) stands in the
# lower compartment; the hand reaches into that compartment beside it, from the arm's ready
# pose.
name: shelf
seed: 0
start: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
goals:
  - [-0.708, -0.155, 0.78, -2.325, 0.057, 3.317, 0.785]
obstacles:
  - {kind: box, size: [2.0, 2.0, 0.05], position: [0.0, 0.0, -0.025]}   # floor
  - {kind: box, size: [0.32, 0.64, 0.04], position: [0.71, 0.0, 0.28]}   # bottom board
  - {kind: box, size: [0.32, 0.64, 0.04], position: [0.71, 0.0, 0.74]}   # middle board
  - {kind: box, size: [0.32, 0.02, 0.78], position: [0.71, 0.33, 0.39]}  # left side
  - {kind: box, size: [0.32, 0.02, 0.78], position: [0.71, -0.33, 0.39]} # right side
  - {kind: box, size: [0.02, 0.68, 0.78], position: [0.88, 0.0, 0.39]}   # back
  - {kind: builtin, name: mug, position: [0.72, -0.18, 0.36]}
