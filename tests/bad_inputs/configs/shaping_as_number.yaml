shaping: 1
