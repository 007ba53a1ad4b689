# BenchMARL task cmarl/traffic_jinan_3x4: cmarl_envs.make('traffic_jinan_3x4', **this file); every key is an env argument.
max_cycles: 720  # the episode limit, BenchMARL's max_steps
context_distribution: train  # or test: the held-out contexts
permute_agents: true  # a new agent-to-entity map each episode
hide_context: true  # agents observe no context feature
masked_actions: raise  # a masked action is an error; "noop" replaces it by the first legal one
