# The no-tube ablation where the uncertainty is large enough to matter:
#   nerfreach evaluate ablation --out results/ablation
# S2 at four times the paper's W and E0 (scenario s2_uncertain), seeds 0-19, both modes: the
# reachable-set MPC beside the same MPC with E(t) = {0} and no chord margin, both simulated
# with the real W and E0.
name: ablation
scenarios: [s2_uncertain]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
modes: [facets, corridor]
variants: [default, no_tube]
