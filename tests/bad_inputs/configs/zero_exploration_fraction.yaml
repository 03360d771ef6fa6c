exploration_fraction: 0
