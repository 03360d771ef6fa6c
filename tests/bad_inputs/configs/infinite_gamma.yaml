gamma: 1e309
