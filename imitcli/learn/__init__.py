"""The imitation loop: Algorithm 1 (dagger), rollouts, world processes, mixing, heads and the agent."""
