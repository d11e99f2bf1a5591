# The agent scenes: the reachable-set MPC (default) beside the constant-velocity predictor,
# under random and adversarial agent controllers (issue 24).
name: agents
scenarios: [crossing, patrol, swarm, conveyor, pursuer]
seeds: [0, 1, 2]
modes: [facets]
variants: [default, constant_velocity]
agent_controllers: [random, adversarial]
