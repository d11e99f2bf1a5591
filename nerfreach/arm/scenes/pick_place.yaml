# A sequence of goals: pick beside a NeRF mug on a table, place on the other side, go home.
#
# A table (a box) in front of the arm carries the built-in mug's hull in its middle; the hand
# reaches down to the table on the left, then on the right (over the mug), then returns.
name: pick_place
seed: 0
start: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
goals:
  - [0.283, 0.055, 0.263, -1.843, -0.014, 1.902, 0.785]    # pick: hand down, left of the mug
  - [-0.263, 0.082, -0.287, -1.803, 0.023, 1.872, 0.785]   # place: right of the mug
  - [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]          # home
via:
  - [0.021, -0.101, -0.018, -1.463, -0.003, 1.372, 0.785]  # high over the mug
via_leg: [1]
obstacles:
  - {kind: box, size: [2.0, 2.0, 0.05], position: [0.0, 0.0, -0.025]}   # floor
  - {kind: box, size: [0.4, 1.0, 0.2], position: [0.55, 0.0, 0.1]}      # table
  - {kind: builtin, name: mug, position: [0.5, 0.0, 0.26]}
