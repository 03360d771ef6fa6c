total_steps: 1234.5
