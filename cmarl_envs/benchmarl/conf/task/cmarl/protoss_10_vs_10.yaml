# BenchMARL task cmarl/protoss_10_vs_10: cmarl_envs.make('protoss_10_vs_10', **this file); every key is an env argument.
max_cycles: 200  # the episode limit, BenchMARL's max_steps
context_distribution: train  # or test: the held-out contexts
permute_agents: true  # a new agent-to-entity map each episode
hide_context: true  # agents observe no context feature
masked_actions: raise  # a masked action is an error; "noop" replaces it by the first legal one
