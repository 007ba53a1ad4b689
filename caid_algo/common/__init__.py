"""What every algorithm shares: the agent, buffer, runner, TD(lambda) targets, defaults and the SB3-shaped base."""
