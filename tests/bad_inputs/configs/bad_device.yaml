device: gpu9
