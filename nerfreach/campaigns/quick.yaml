# A small campaign for tests and benchmarks: S2, four seeds, the default planner and the
# no-tube ablation, 8 s of simulated time each.
name: quick
scenarios: [s2]
seeds: [0, 1, 2, 3]
modes: [facets]
variants: [default, no_tube]
duration_s: 8
