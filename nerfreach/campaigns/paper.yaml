# The paper's campaign:
#   nerfreach evaluate nerfreach/campaigns/paper.yaml --out results
# S1 and S2 with seeds 0-99: the reachable-set MPC beside the no-tube ablation, the same QP in
# CVXPY, and the open-loop GCS baseline.
name: paper
scenarios: [s1, s2]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23,
        24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45,
        46, 47, 48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59, 60, 61, 62, 63, 64, 65, 66, 67,
        68, 69, 70, 71, 72, 73, 74, 75, 76, 77, 78, 79, 80, 81, 82, 83, 84, 85, 86, 87, 88, 89,
        90, 91, 92, 93, 94, 95, 96, 97, 98, 99]
modes: [facets]
variants: [default, no_tube, cvxpy, gcs_open_loop]
groups:
  # The hard scenes, in both modes (the corridor mode follows a route through them), with
  # the ablation and the open-loop baseline; ten seeds each (the seed draws W and E0, and
  # the clutter scenes' obstacles).
  - scenarios: [forest, window, slalom, bugtrap, maze, clutter100, noroute]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    modes: [facets, corridor]
    variants: [default, no_tube, gcs_open_loop]
  # 1000 obstacles: a facets-mode run takes minutes (its rows grow with the obstacles, the
  # corridor's do not), so three seeds.
  - scenarios: [clutter1000]
    seeds: [0, 1, 2]
    modes: [facets, corridor]
    variants: [default, no_tube, gcs_open_loop]
