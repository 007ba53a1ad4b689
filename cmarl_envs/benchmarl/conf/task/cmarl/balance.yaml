# BenchMARL task cmarl/balance: cmarl_envs.make('balance', **this file); every key is an env argument.
# VMAS's balance (BenchMARL's vmas/balance: 4 agents, package mass 5, 100 steps) in our engine.
max_cycles: 100  # the episode limit, BenchMARL's max_steps
context_distribution: train  # or test: the held-out contexts
permute_agents: true  # a new agent-to-entity map each episode
hide_context: true  # agents observe no context feature
