net_arch: [1.7]
