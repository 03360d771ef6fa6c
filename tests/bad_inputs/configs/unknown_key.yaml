batchsize: 256
