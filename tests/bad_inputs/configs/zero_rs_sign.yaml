rs_sign: 0
