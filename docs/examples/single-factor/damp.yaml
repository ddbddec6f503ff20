description: the paper's conditions with the damping scale of the training range
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
  damping_scale: [0.85, 1.15]
