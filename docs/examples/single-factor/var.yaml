description: the paper's conditions with the stride variability of the training range
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
  stride_variability: [0.0, 1.0]
