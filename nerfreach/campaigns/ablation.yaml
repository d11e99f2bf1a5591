# The tube ablation under random and adversarial errors (144 runs, ~12 min on 2 free cores):
#   nerfreach evaluate ablation --out results/ablation --workers 2
# The forest and the window in corridor mode, S1 and S2 in facets mode, seeds 0-2: the
# reachable-set MPC beside the same MPC without a tube (`no_tube`), both simulated with
# random and with adversarial errors at 1, 2 and 4 times the W and E0 they were built for.
# 1× is within the design bounds (the default's guarantee applies); 2× and 4× are stress
# tests. 12 s of simulated time each (every scene's goal is reached in under 7 s).
name: ablation
scenarios: [forest, window]
seeds: [0, 1, 2]
modes: [corridor]
errors: [random, adversarial]
error_scales: [1, 2, 4]
variants: [default, no_tube]
duration_s: 12
groups:
  - scenarios: [s1, s2]
    seeds: [0, 1, 2]
    modes: [facets]
    errors: [random, adversarial]
    error_scales: [1, 2, 4]
    variants: [default, no_tube]
    duration_s: 12
