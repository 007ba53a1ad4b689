# BenchMARL task cmarl/reverse_transport: cmarl_envs.make('reverse_transport', **this file); every key is an env argument.
max_cycles: 100  # the episode limit, BenchMARL's max_steps
context_distribution: train  # or test: the held-out contexts
permute_agents: true  # a new agent-to-entity map each episode
hide_context: true  # agents observe no context feature
