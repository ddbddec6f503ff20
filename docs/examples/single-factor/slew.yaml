description: the paper's conditions with the servo slew of the training range
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [5.0, 5.0]
  servo_slew_deg_per_s: [300.0, 500.0]
