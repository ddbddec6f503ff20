description: the paper's conditions with the servo latency of the training range
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
  servo_latency_s: [0.0, 0.04]
