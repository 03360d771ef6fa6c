n_envs: 4
