gamma: null
