action_noise: -0.1
