"""The agent runtime: the agent program, its clocks, neighbour tables, link statistics and resume."""
