description: the paper's conditions at all walking speeds of the training range
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
  walking_speed_m_s: all
