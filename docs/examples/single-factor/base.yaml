description: the paper's conditions (as nominal.yaml) on seeds 720000-720007
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
