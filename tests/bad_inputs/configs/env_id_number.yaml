env_id: 5
