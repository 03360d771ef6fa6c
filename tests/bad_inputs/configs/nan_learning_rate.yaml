learning_rate: .nan
