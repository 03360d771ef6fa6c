net_arch: "[64, 64]"
