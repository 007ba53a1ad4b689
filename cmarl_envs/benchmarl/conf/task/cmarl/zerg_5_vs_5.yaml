# BenchMARL task cmarl/zerg_5_vs_5: cmarl_envs.make('zerg_5_vs_5', **this file); every key is an env argument.
max_cycles: 200  # the episode limit, BenchMARL's max_steps
context_distribution: train  # or test: the held-out contexts
permute_agents: true  # a new agent-to-entity map each episode
hide_context: true  # agents observe no context feature
masked_actions: raise  # a masked action is an error; "noop" replaces it by the first legal one
