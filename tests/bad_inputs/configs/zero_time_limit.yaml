max_episode_steps: 0
