# The campaign behind the README's navigation table (about 250 runs, ~15 min on 2 cores):
#   nerfreach evaluate readme --out results/readme --workers 2
# S1 and S2 with seeds 0-19 in both modes, beside the no-tube ablation; the same QP in CVXPY
# and the open-loop GCS baseline on five seeds; the hard scenes on three seeds in corridor
# mode (with the ablation) and in facets mode (clutter1000 left to paper.yaml: a facets run
# there takes minutes).
name: readme
scenarios: [s1, s2]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
modes: [facets, corridor]
variants: [default, no_tube]
groups:
  - scenarios: [s1, s2]
    seeds: [0, 1, 2, 3, 4]
    modes: [facets]
    variants: [cvxpy, gcs_open_loop]
  - scenarios: [forest, window, slalom, bugtrap, maze, clutter100, clutter1000, noroute]
    seeds: [0, 1, 2]
    modes: [corridor]
    variants: [default, no_tube]
  - scenarios: [forest, window, slalom, bugtrap, maze, clutter100, noroute]
    seeds: [0, 1, 2]
    modes: [facets]
    variants: [default]
