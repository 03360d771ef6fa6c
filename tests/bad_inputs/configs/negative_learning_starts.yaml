learning_starts: -1
