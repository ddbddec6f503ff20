description: the paper's conditions with the sensor noise, offset and drift of the training range
seeds: {start: 720000, count: 8}
strides: 3
randomisation:
  force_noise_N: [2.0, 10.0]
  force_offset_N: [-15.0, 15.0]
  force_drift_N_per_s: [-2.0, 2.0]
