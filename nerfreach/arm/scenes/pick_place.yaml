# A sequence of goals: pick beside a NeRF mug on a table, place on the other side, go home.
#
# A table (a box) in front of the arm carries the built-in mug's hull in its middle; the hand
# reaches down to the table on the left, then on the right (over the mug), then returns.
name: pick_place
seed: 0
start: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
goals:
  - [0.289, 0.093, 0.258, -1.947, -0.026, 2.04, 0.784]     # pick: hand down, left of the mug
  - [-0.256, 0.108, -0.294, -1.929, 0.034, 2.029, 0.784]   # place: right of the mug
  - [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]          # home
via:
  - [0.034, -0.191, -0.029, -1.872, -0.007, 1.684, 0.784]  # over the mug
via_leg: [1]
obstacles:
  - {kind: box, size: [2.0, 2.0, 0.05], position: [0.0, 0.0, -0.025]}   # floor
  - {kind: box, size: [0.4, 1.0, 0.2], position: [0.55, 0.0, 0.1]}      # table
  - {kind: builtin, name: mug, position: [0.5, 0.0, 0.26]}
